// The training region: nothing added where closed loops stay in the domain, and the pendulum's
// domain grown along the trajectories that leave it.
#include "xtfc/training_region.h"

#include "tests/test_problems.h"

namespace xtfc {
namespace {

// The pendulum driver's scales (paper_cli.cc) at its earlier size, without its lambda and the
// rollout fit: these tests pin the region's rule on the fits it was measured on.
SolverOptions PendulumDriverOptions() {
  SolverOptions options;
  options.rollouts.starts = 0;
  options.model.num_hidden = 200;
  options.num_points = 2000;
  options.model.weight_scale = 1;
  options.model.bias_scale = 1;
  options.policy_iterations = 0;
  return options;
}

// Problem 2's optimal trajectories stay in [-1, 1]^2 (V* = x1^2 / 2 + x2^2 decreases along
// them, and its level sets inside the box are ellipses inside it... up to the corners): the
// region stays the domain and one solve is made.
TEST(TrainingRegion, NothingAddedWhereTrajectoriesStayInside) {
  const Nonlinear problem;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, SolverOptions(), &model, &summary)) << summary.message;
  EXPECT_EQ(summary.region_rounds, 1);
  EXPECT_EQ(summary.region_points, 0);
  EXPECT_EQ(summary.training_lower, problem.domain.lower);
  EXPECT_EQ(summary.training_upper, problem.domain.upper);
  EXPECT_EQ(summary.region_diverged, 0);
  TrainingRegionOptions options;
  const TrajectoryTube tube = SampleTrajectoryTube(problem, model, problem.domain.lower,
                                                   problem.domain.upper, options, 100, 1);
  EXPECT_EQ(tube.states_outside, 0);
  EXPECT_EQ(tube.points.rows(), 0);
  EXPECT_GE(tube.trajectories, 4 + 32);  // the corners and 16 per state
  // The LQR's closed loop leaves the box here, but far above V's cost (it is not optimal), so
  // its runs add nothing at the default gap; at a gap of 100 they do.
  options.lqr_runs = true;
  EXPECT_EQ(SampleTrajectoryTube(problem, model, problem.domain.lower, problem.domain.upper,
                                 options, 100, 1).states_outside, 0);
  options.lqr_run_gap = 100;
  const TrajectoryTube with_lqr = SampleTrajectoryTube(problem, model, problem.domain.lower,
                                                       problem.domain.upper, options, 100, 1);
  EXPECT_GT(with_lqr.lqr_states_outside, 0);
  EXPECT_EQ(with_lqr.states_outside, with_lqr.lqr_states_outside);
  EXPECT_LE(with_lqr.max_gap, 1e-6);
}

// The torque-limited pendulum (tanh limit, the driver's settings) cannot stop before
// x1 = pi/2 from the box's upper corners: the region grows along those trajectories, the
// training box holds them, and the closed loop from the domain's boundary stays inside it.
TEST(TrainingRegion, GrowsAlongTrajectoriesThatLeave) {
  Pendulum problem;
  problem.control_limits.type = ControlLimitType::kTanh;
  SolverOptions options = PendulumDriverOptions();
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  EXPECT_EQ(summary.region_rounds, 2) << summary.region_note;
  EXPECT_EQ(summary.region_points, 1000);
  EXPECT_EQ(summary.num_points, 3000);
  EXPECT_LT(summary.training_lower[0], -M_PI / 2);
  EXPECT_GT(summary.training_upper[0], M_PI / 2);
  EXPECT_EQ(summary.region_states_outside, 0);
  EXPECT_EQ(summary.region_diverged, 0);
  // V and its own closed loop agree from the boundary (measured 4e-5 median).
  EXPECT_LT(summary.region_median_gap, 1e-3);

  // --training_region=domain, or one round, never grows it.
  options.region.type = TrainingRegion::kDomain;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  EXPECT_EQ(summary.region_rounds, 1);
  EXPECT_EQ(summary.training_upper, problem.domain.upper);
  options.region.type = TrainingRegion::kTrajectories;
  options.region.rounds = 1;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  EXPECT_EQ(summary.region_rounds, 1);
  EXPECT_GT(summary.region_states_outside, 0);  // and it says the loop leaves the box

  // The runs split over threads give the same tube, point for point.
  TrainingRegionOptions one, three;
  one.num_threads = 1;
  three.num_threads = 3;
  const TrajectoryTube a = SampleTrajectoryTube(problem, model, problem.domain.lower,
                                                problem.domain.upper, one, 200, 5);
  const TrajectoryTube b = SampleTrajectoryTube(problem, model, problem.domain.lower,
                                                problem.domain.upper, three, 200, 5);
  EXPECT_GT(a.states_outside, 0);
  EXPECT_EQ(a.states_outside, b.states_outside);
  EXPECT_EQ(a.points, b.points);
  EXPECT_EQ(a.median_gap, b.median_gap);
  EXPECT_EQ(a.max_gap, b.max_gap);
  EXPECT_EQ(a.upper, b.upper);
  one.num_threads = 0;
  std::string error;
  EXPECT_FALSE(one.IsValid(&error));
  EXPECT_EQ(error, "region_threads must be in [1, 1024], got 0");
}

// The limited LQR's closed loop goes where a model's own does not. With V = 10 x^T P x (P the LQR
// value) the model's closed loop heads straight home from the cube's boundary and stays in it,
// while under Q = diag(1, 2, 3) the LQR's swings out of it (to x2 ~ 1.3 from the corner
// (1, 1, -1)), at a cost far below this V. Only the LQR's runs add those states, only when asked,
// and only where points are sampled; the gaps are the model's either way.
TEST(TrainingRegion, LqrRunsAddWhereTheModelsLoopStaysInside) {
  Detumbling problem;
  problem.state_weight = Eigen::Vector3d(1, 2, 3);
  const LqrResult lqr = SolveLqr(problem);
  ASSERT_TRUE(lqr.success) << lqr.message;
  ValueModelOptions model_options;
  model_options.num_hidden = 4;
  ValueModel model(model_options, Eigen::Vector3d::Ones());
  model.mutable_beta()->setZero();
  model.set_quadratic(10 * lqr.p);
  TrainingRegionOptions options;
  options.lqr_runs = false;
  const Eigen::VectorXd lower = problem.domain.lower, upper = problem.domain.upper;
  const TrajectoryTube alone = SampleTrajectoryTube(problem, model, lower, upper, options, 100, 1,
                                                    nullptr, nullptr, &lqr);
  EXPECT_EQ(alone.states_outside, 0);
  EXPECT_EQ(alone.points.rows(), 0);
  options.lqr_runs = true;
  const TrajectoryTube with_lqr = SampleTrajectoryTube(problem, model, lower, upper, options, 100,
                                                       1, nullptr, nullptr, &lqr);
  EXPECT_GT(with_lqr.lqr_states_outside, 0);
  EXPECT_EQ(with_lqr.states_outside, with_lqr.lqr_states_outside);
  EXPECT_EQ(with_lqr.points.rows(), 100);
  EXPECT_GT(with_lqr.upper[1], 1.25);
  EXPECT_LT(with_lqr.upper[1], 1.45);
  EXPECT_EQ(with_lqr.median_gap, alone.median_gap);
  EXPECT_EQ(with_lqr.max_gap, alone.max_gap);
  EXPECT_EQ(with_lqr.diverged + with_lqr.unsettled, alone.diverged + alone.unsettled);
  // Without points to sample (the solver's checks of a round) the LQR's runs are not made.
  const TrajectoryTube check = SampleTrajectoryTube(problem, model, lower, upper, options, 0, 1,
                                                    nullptr, nullptr, &lqr);
  EXPECT_EQ(check.states_outside, 0);
  EXPECT_EQ(check.lqr_states_outside, 0);
}

// Under the hard (clipped) limit the domain's fit (200 features, lambda = 0) loses closed-loop
// runs from the domain's boundary. A round that loses fewer is kept, whatever the gaps do: a lost
// run is a controller that fails. (Where the grown fit fails on the domain itself the round is
// rejected: the driver test PendulumClippedRegionRejected pins that rule.)
TEST(TrainingRegion, KeptWhereItLosesFewerRuns) {
  Pendulum problem;  // clipped
  SolverOptions options = PendulumDriverOptions();
  options.region.rounds = 1;
  ValueModel model;
  SolverSummary domain, grown;
  ASSERT_TRUE(Solve(problem, options, &model, &domain)) << domain.message;
  EXPECT_EQ(domain.region_rounds, 1);
  const int lost_on_domain = domain.region_diverged + domain.region_unsettled;
  EXPECT_GT(lost_on_domain, 0);
  options.region.rounds = 2;
  ASSERT_TRUE(Solve(problem, options, &model, &grown)) << grown.message;
  EXPECT_EQ(grown.region_rounds, 2) << grown.region_note;
  EXPECT_EQ(grown.region_points, 1000);
  EXPECT_LT(grown.region_diverged + grown.region_unsettled, lost_on_domain);
  EXPECT_GT(grown.training_upper[1], problem.domain.upper[1]);
}

// The pendulum under its tanh limit at the driver's settings, at the feature draw of its --seed=8:
// growing the region takes the boundary's worst closed-loop gap down by orders of magnitude, while
// the median, at the closed-loop integration's accuracy, drifts up. Below a tenth of the rollout
// tolerance the median agrees either way, so the round is kept; asked for exact agreement (a
// tolerance of 0) the median's drift rejects it.
TEST(TrainingRegion, KeptWhereTheWorstStartImprovesAndTheMedianAgreesAlready) {
  Pendulum problem;
  problem.control_limits.type = ControlLimitType::kTanh;
  SolverOptions options = PendulumDriverOptions();  // then at the driver's size, scale and lambda
  options.model.num_hidden = 300;
  options.num_points = 3000;
  options.model.weight_scale = 2;
  options.regularization = 1e-28;
  options.model.seed = DeriveSeed(8, 0);
  options.sampling_seed = DeriveSeed(8, 1);
  ValueModel model;
  SolverSummary kept, strict;
  ASSERT_TRUE(Solve(problem, options, &model, &kept)) << kept.message;
  EXPECT_EQ(kept.region_rounds, 2) << kept.region_note;
  EXPECT_GT(kept.training_upper[1], problem.domain.upper[1]);
  options.rollouts.tolerance = 0;
  ASSERT_TRUE(Solve(problem, options, &model, &strict)) << strict.message;
  EXPECT_EQ(strict.region_rounds, 1);
  EXPECT_NE(strict.region_note.find("agreed less"), std::string::npos) << strict.region_note;
  // The neurons start the grown solve from their warm start, not from a fit: nothing to retry.
  EXPECT_EQ(strict.region_note.find("LQR value"), std::string::npos) << strict.region_note;
  EXPECT_EQ(strict.spline_start, SplineStart::kNone);
}

// The clipped pendulum with Q = diag(5, 0.2) on a coarse spline (cells of 0.25 half widths), at
// the driver's --seed=1: the grown solve from the last V's fit, the start of lower HJB cost
// (10 against the LQR value's 112), widens the boundary's worst closed-loop gap, and the round
// is rejected; solved again from the LQR value it narrows it, and that round is kept.
TEST(TrainingRegion, ARoundRejectedFromTheLastVIsSolvedAgainFromTheLqrValue) {
  Pendulum problem;  // clipped
  problem.state_weight << 5, 0.2;
  SolverOptions options;
  options.model.basis = Basis::kSpline;
  options.model.spline_spacing = 0.25;
  options.model.origin_constraint = OriginConstraint::kValueGradientHessian;
  options.num_points = 3000;
  options.model.seed = DeriveSeed(1, 0);
  options.sampling_seed = DeriveSeed(1, 1);
  options.rollouts.starts = 0;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  EXPECT_EQ(summary.region_rounds, 2) << summary.region_note;
  EXPECT_EQ(summary.spline_start, SplineStart::kLqrValue);
  EXPECT_NE(summary.region_note.find("grown from the LQR value: from the last V's fit, "),
            std::string::npos)
      << summary.region_note;
  EXPECT_GT(summary.training_upper[1], problem.domain.upper[1]);
  EXPECT_LT(summary.region_max_gap, 0.02);
}

TEST(TrainingRegion, OptionsValidation) {
  std::string error;
  TrainingRegionOptions o;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.rounds = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("region_rounds"), std::string::npos);
  o = TrainingRegionOptions();
  o.point_share = 0;
  EXPECT_FALSE(o.IsValid(&error));
  o = TrainingRegionOptions();
  o.max_growth = 1;
  EXPECT_FALSE(o.IsValid(&error));
  o = TrainingRegionOptions();
  o.lqr_run_gap = -0.1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("region_lqr_run_gap"), std::string::npos);
  TrainingRegion r;
  EXPECT_TRUE(StringToTrainingRegion("Trajectories", &r));
  EXPECT_EQ(r, TrainingRegion::kTrajectories);
  EXPECT_FALSE(StringToTrainingRegion("box", &r));
}

// The largest sublevel set inside the box for V = x^T P x (the double integrator's V*): c is
// the least V on the boundary, min(p11 - p12^2 / p22, p22 - p12^2 / p11) on the edges, and V
// decreases along the optimal closed loop everywhere in it.
TEST(SublevelSet, LeastValueOnTheBoundary) {
  const DoubleIntegrator problem;
  ValueModel model(ValueModelOptions(), Eigen::Vector2d(1, 1));
  const Linearization lin = Linearize(problem);
  const Eigen::MatrixXd p = SolveLqr(lin.a, lin.b, lin.q, lin.r).p;
  model.set_quadratic(p);
  const PointMatrix grid = ValidationPoints(problem.domain.lower, problem.domain.upper, 1);
  const SublevelReport report =
      SublevelSet(problem, model, problem.domain.lower, problem.domain.upper, grid);
  const double c = std::min(p(0, 0) - p(0, 1) * p(0, 1) / p(1, 1),
                            p(1, 1) - p(0, 1) * p(0, 1) / p(0, 0));
  // 20000 boundary samples resolve the minimum of a smooth quadratic to ~(4 / 20000)^2.
  EXPECT_NEAR(report.level, c, 1e-6);
  EXPECT_GE(report.level, c);
  int inside = 0;
  for (int i = 0; i < grid.rows(); ++i) inside += model.Value(grid.row(i).data()) <= report.level;
  EXPECT_DOUBLE_EQ(report.domain_fraction, static_cast<double>(inside) / grid.rows());
  EXPECT_GT(report.domain_fraction, 0.3);
  EXPECT_EQ(report.not_decreasing, 0);
}

// Every corner and 16 starts per state up to six states; above, 64 in place of 2^n, so the
// boundary runs grow with n; a given count is kept.
TEST(TrainingRegion, BoundaryStartsGrowLinearlyAboveSixStates) {
  TrainingRegionOptions options;
  EXPECT_EQ(internal::TubeStarts(options, 2), 4 + 32);
  EXPECT_EQ(internal::TubeStarts(options, 6), 64 + 96);
  EXPECT_EQ(internal::TubeStarts(options, 7), 64 + 112);
  EXPECT_EQ(internal::TubeStarts(options, 12), 64 + 192);
  options.starts = 9;
  EXPECT_EQ(internal::TubeStarts(options, 12), 9);
}

}  // namespace
}  // namespace xtfc
