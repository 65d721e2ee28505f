#include "xtfc/simulation.h"

#include <cmath>

#include "tests/test_problems.h"

namespace xtfc {
namespace {

// Under the exact optimal policy the realised cost J(x0) over a long horizon is V*(x0): checks
// the integrator and the accumulated-cost state together. 20 s leaves exp(-0.87 * 20) ~ 3e-8 of
// V in the tail; the 1e-10 tolerances keep the integration error far below that.
TEST(Simulate, ExactPolicyRealisesTheValue) {
  const DoubleIntegrator problem;
  SimulationOptions options;
  options.horizon = 20;
  options.output_step = 0.05;
  options.abs_tolerance = options.rel_tolerance = 1e-10;
  const double x0[2] = {0.7, -0.4};
  const Trajectory t = Simulate(problem, ExactController(problem), x0, options);
  ASSERT_TRUE(t.finite);
  ASSERT_EQ(t.t.size(), 401u);
  EXPECT_DOUBLE_EQ(t.t.back(), 20.0);
  double v;
  ASSERT_TRUE(ExactValue(problem, x0, &v));
  EXPECT_NEAR(t.cost.back(), v, 1e-6 * v);
  EXPECT_LT(internal::Norm(t.final_state(2), 2), 1e-6);
  // The recorded control is the policy at the recorded state.
  EXPECT_NEAR(t.u[0], -x0[0] - std::sqrt(3.0) * x0[1], 1e-12);
}

// Closed form check of the integration itself: x' = x2, x2' = u with u = 0 is x1 = x1(0) + t x2(0).
TEST(Simulate, OpenLoopMatchesTheClosedForm) {
  const DoubleIntegrator problem;
  SimulationOptions options;
  options.horizon = 2;
  options.output_step = 0.5;
  const double x0[2] = {0.1, 0.3};
  const Trajectory t =
      Simulate(problem, [](const double*, double* u) { u[0] = 0; }, x0, options);
  ASSERT_EQ(t.t.size(), 5u);
  EXPECT_NEAR(t.x[2 * 4], 0.1 + 2 * 0.3, 1e-9);
  // J = int q |x|^2 = 0.5 * int (0.1 + 0.3 s)^2 + 0.09 ds over [0, 2].
  const double expected = 0.5 * (((0.1 + 0.6) * (0.1 + 0.6) * (0.1 + 0.6) - 0.001) / 0.9 + 0.18);
  EXPECT_NEAR(t.cost.back(), expected, 1e-9);
}

// Problem 1 solved at the defaults, and ten seeded starts in its domain.
struct SolvedDoubleIntegrator {
  SolvedDoubleIntegrator() {
    SolverSummary summary;
    EXPECT_TRUE(Solve(problem, SolverOptions(), &model, &summary)) << summary.message;
  }
  const DoubleIntegrator problem;
  ValueModel model;
  const PointMatrix starts = SamplePoints(Sampling::kUniform, problem.domain.lower,
                                          problem.domain.upper, 10, 4);
};

TEST(MonteCarlo, LearnedDoubleIntegratorMatchesExactAndLqr) {
  const SolvedDoubleIntegrator solved;
  SimulationOptions options;
  options.horizon = 15;
  const MonteCarloResult mc = RunMonteCarlo(solved.problem, solved.model, solved.starts, options);
  EXPECT_EQ(mc.report.trajectories, 10);
  EXPECT_EQ(mc.report.converged_fraction, 1.0);
  EXPECT_EQ(mc.lqr.size(), 10u);
  EXPECT_EQ(mc.exact.size(), 10u);
  // Linear problem: the learned, LQR and exact policies coincide to the fit's accuracy; the gap
  // is the 1e-6 ODE tolerance's.
  EXPECT_NEAR(mc.report.mean_cost_ratio_vs_lqr, 1.0, 1e-5);
  EXPECT_LT(mc.report.median_cost_gap, 1e-4);
}

// A learned loop a little off the LQR gain costs a little more than the LQR loop. It is counted
// as worse once that excess is above what the integration can leave (ten times its tolerances),
// and not below: from the box's corners, with V = 1.03 x^T P x the excess is 2.6e-4 and 3.9e-4 of
// J, over ten times the margin; with V = 1.0003 x^T P x it is 4e-8.
TEST(MonteCarlo, CountsASmallExcessOverTheLqrAsWorse) {
  const DoubleIntegrator problem;
  const PointMatrix starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 4, 1);
  SimulationOptions options;
  options.horizon = 30;
  for (const double s : {1.03, 1.0003}) {
    const MonteCarloResult mc =
        RunMonteCarlo(problem, testing::ScaledLqrValue(problem, s), starts, options);
    EXPECT_EQ(mc.report.worse_than_lqr, s > 1.01 ? 4 : 0) << s;
    EXPECT_GT(mc.report.max_excess_over_lqr, s > 1.01 ? 3e-4 : 0) << s;
    EXPECT_LT(mc.report.max_excess_over_lqr, s > 1.01 ? 5e-4 : 1e-6) << s;
  }
}

// Runs that the step cap ends before the horizon are counted, the learned and the LQR ones alike.
TEST(MonteCarlo, CountsRunsEndedByTheStepCap) {
  const DoubleIntegrator problem;
  const PointMatrix starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 3, 1);
  const ValueModel model = testing::ScaledLqrValue(problem, 1.0);
  SimulationOptions options;
  options.horizon = 30;
  EXPECT_EQ(RunMonteCarlo(problem, model, starts, options).report.step_capped, 0);
  options.max_steps = 5;
  const MonteCarloResult capped = RunMonteCarlo(problem, model, starts, options);
  EXPECT_EQ(capped.report.step_capped, 6);
  EXPECT_LT(capped.learned[0].t.back(), options.horizon);
}

// Over a horizon far too short for the runs to come home, V still agrees with its closed loop:
// what is left at the horizon is counted at x(T)^T P x(T), which here is V* itself.
TEST(MonteCarlo, ShortHorizonCountsWhatIsLeft) {
  const SolvedDoubleIntegrator solved;
  SimulationOptions options;
  options.horizon = 0.5;
  const MonteCarloResult mc = RunMonteCarlo(solved.problem, solved.model, solved.starts, options);
  EXPECT_EQ(mc.report.converged_fraction, 0.0);
  EXPECT_LT(mc.report.median_cost_gap, 1e-4);
  EXPECT_NEAR(mc.report.mean_cost_ratio_vs_lqr, 1.0, 1e-5);
  // Without the tail the run's cost is well below V: the gap above is the tail's doing.
  EXPECT_LT(mc.learned[0].cost.back(), 0.9 * solved.model.Value(solved.starts.row(0).data()));
}

// The clipped LQR comparison honours the box, and the tanh one stays inside it.
TEST(LqrController, Limits) {
  Pendulum pendulum;
  std::string error;
  const Controller clipped = LqrController(pendulum, &error);
  ASSERT_TRUE(clipped) << error;
  const double far[2] = {1.5, 2.0};
  double u;
  clipped(far, &u);
  EXPECT_EQ(u, -8.0);
  pendulum.control_limits.type = ControlLimitType::kTanh;
  const Controller smooth = LqrController(pendulum, &error);
  smooth(far, &u);
  EXPECT_GT(u, -8.0);
  EXPECT_LT(u, -7.0);
}

TEST(SimulationOptions, Validation) {
  SimulationOptions options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error));
  options.horizon = -1;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("horizon"), std::string::npos);
  options = SimulationOptions();
  options.abs_tolerance = std::nan("");
  EXPECT_FALSE(options.IsValid(&error));
  // Below double precision near the origin the steps collapse; above 1 it is no integration.
  for (const double bad : {1e-16, 1e-300, 2.0, 1e100}) {
    options.abs_tolerance = bad;
    EXPECT_FALSE(options.IsValid(&error)) << bad;
    EXPECT_NE(error.find("ode_abs_tolerance: must be in [1e-15, 1]"), std::string::npos) << error;
  }
}

// The fixed-step integrator agrees with the adaptive one on a smooth closed loop, and stops (not
// completed) when the state leaves its bound.
TEST(SimulateOnMesh, AgreesWithTheAdaptiveIntegrator) {
  const Nonlinear problem;
  const Controller exact = ExactController(problem);
  SimulationOptions options;
  options.horizon = 8;
  options.output_step = 0.02;
  options.abs_tolerance = options.rel_tolerance = 1e-10;
  const double x0[2] = {0.9, -0.6};
  const Trajectory adaptive = Simulate(problem, exact, x0, options);
  std::vector<double> mesh;
  for (int k = 0; k <= 400; ++k) mesh.push_back(0.02 * k);
  const Trajectory fixed = SimulateOnMesh(problem, exact, x0, mesh, 4);
  ASSERT_TRUE(fixed.completed);
  ASSERT_EQ(fixed.t.size(), adaptive.t.size());
  // RK4 at h = 0.005 on rates ~1: ~1e-10.
  EXPECT_NEAR(fixed.cost.back(), adaptive.cost.back(), 1e-8);
  EXPECT_NEAR(fixed.x[fixed.x.size() - 1], adaptive.x[adaptive.x.size() - 1], 1e-8);
  const Trajectory bounded = SimulateOnMesh(problem, exact, x0, mesh, 4, 0.5);
  EXPECT_FALSE(bounded.completed);
  EXPECT_TRUE(bounded.finite);
  EXPECT_EQ(bounded.t.size(), 1u);  // it leaves |x| <= 0.5 in the first step
}

// A policy that flips sign across x2 = 0 makes the adaptive step size collapse; the step cap
// ends the run, which reports it did not complete, instead of running for ever.
TEST(Simulate, StepCapEndsAChatteringRun) {
  const DoubleIntegrator problem;
  SimulationOptions options;
  options.horizon = 5;
  options.output_step = 0.5;
  options.max_steps = 2000;
  const Controller bang = [](const double* x, double* u) { u[0] = x[1] > 0 ? -1.0 : 1.0; };
  const double x0[2] = {0.0, 0.3};
  const Trajectory run = Simulate(problem, bang, x0, options);
  EXPECT_FALSE(run.completed);
  EXPECT_LT(run.t.back(), options.horizon);
}

// An output step far longer than the loop's time constants: the first trial step overflows, and
// its NaN error estimate must not be taken for a small one. The run stays finite until the step
// cap ends it, long after it came home, and its last sample, where it stopped, has cost V*(x0).
TEST(Simulate, OverlongFirstStepIsRetried) {
  const DoubleIntegrator problem;
  SimulationOptions options;
  options.horizon = 1e9;
  options.output_step = 1e8;
  const double x0[2] = {0.7, -0.4};
  const Trajectory t = Simulate(problem, ExactController(problem), x0, options);
  EXPECT_TRUE(t.finite);
  EXPECT_FALSE(t.completed);
  ASSERT_EQ(t.t.size(), 2u);
  EXPECT_GT(t.t.back(), 100.0);
  EXPECT_LT(t.t.back(), options.output_step);
  double v;
  ASSERT_TRUE(ExactValue(problem, x0, &v));
  EXPECT_NEAR(t.cost.back(), v, 1e-4 * v);
}
}  // namespace
}  // namespace xtfc
