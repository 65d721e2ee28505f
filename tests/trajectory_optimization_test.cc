// The trajectory optimiser against every closed form the project has, and its own behaviour
// where none exists (limits, an open-loop-unstable plant, the tanh limit's cost).
#include "xtfc/trajectory_optimization.h"

#include <cmath>

#include "tests/install_test/project/oscillator.h"
#include "tests/test_problems.h"

namespace xtfc {
namespace {

// The verifier against closed forms: relative error of J_opt (README, Verification).
constexpr double kClosedFormTolerance = 1e-6;

template <typename Problem>
void ExpectMatchesClosedForm(const Problem& problem, int starts) {
  const PointMatrix x0 = SpreadPoints(problem.domain.lower, problem.domain.upper, starts, 4);
  const TrajectoryOptimizerOptions options;
  for (int s = 0; s < x0.rows(); ++s) {
    const TrajectoryOptimum opt = OptimizeTrajectory(problem, x0.row(s).data(), options);
    ASSERT_TRUE(opt.success) << opt.message;
    EXPECT_TRUE(opt.converged);
    double exact = 0;
    ASSERT_TRUE(ExactValue(problem, x0.row(s).data(), &exact));
    EXPECT_LE(std::abs(opt.cost - exact), kClosedFormTolerance * exact) << x0.row(s);
    // Its own error estimate is no smaller than its error (it is conservative by design).
    EXPECT_GE(opt.error_estimate + 1e-12 * exact, std::abs(opt.cost - exact)) << x0.row(s);
    EXPECT_LE(opt.max_defect, 1e-9 * std::max(1.0, x0.row(s).cwiseAbs().maxCoeff()));
  }
}

TEST(OptimizeTrajectory, DoubleIntegratorClosedForm) {
  ExpectMatchesClosedForm(DoubleIntegrator(), 6);
}

TEST(OptimizeTrajectory, NonlinearClosedForm) { ExpectMatchesClosedForm(Nonlinear(), 6); }

TEST(OptimizeTrajectory, DetumblingClosedFormWhenQRIsKSquared) {
  Detumbling problem;
  problem.state_weight = Eigen::Vector3d(4, 2, 1);
  problem.control_weight = Eigen::Vector3d(0.25, 0.5, 1).asDiagonal();  // Q R = I, k = 1
  double k = 0;
  ASSERT_TRUE(problem.ExactGain(&k));
  ExpectMatchesClosedForm(problem, 4);
}

// A non-quadratic V*: the LQR terminal cost is exact only to O(|x(T)|^3) here.
TEST(OptimizeTrajectory, NonQuadraticClosedForm) {
  ExpectMatchesClosedForm(testing::QuarticValue(), 6);
}

TEST(OptimizeTrajectory, OscillatorUserProblemClosedForm) {
  ExpectMatchesClosedForm(Oscillator(), 6);
}

// Under a torque box the optimum saturates; the box holds at every node, and the optimum beats
// (or ties) the clipped LQR's realised cost, as an optimum must.
TEST(OptimizeTrajectory, ClippedPendulumRespectsTheBox) {
  Pendulum problem;  // |u| <= 8, clipped; open-loop unstable (sin x1)
  const double x0[2] = {1.41, 1.8};
  const TrajectoryOptimum opt = OptimizeTrajectory(problem, x0, TrajectoryOptimizerOptions());
  ASSERT_TRUE(opt.success) << opt.message;
  EXPECT_TRUE(opt.converged);
  double lowest = 0, highest = 0;
  for (double u : opt.u) {
    lowest = std::min(lowest, u);
    highest = std::max(highest, u);
  }
  // The box is met to the multipliers' tolerance (1e-10 of its width, 16), and saturates.
  EXPECT_GE(lowest, -8 - 1e-8);
  EXPECT_LE(highest, 8 + 1e-8);
  EXPECT_LT(lowest, -8 + 1e-6);
  // It leaves the domain (x1 <= pi/2): the reason the training region is not the box.
  double reach = 0;
  for (size_t k = 0; k < opt.t.size(); ++k) reach = std::max(reach, opt.x[2 * k]);
  EXPECT_GT(reach, M_PI / 2);
}

// Three torques on their bounds for most of the way home, from near a corner of the box: the
// continuity defects close only if the multipliers converge fast enough (the defect penalty,
// README "Without a closed form: verification").
TEST(OptimizeTrajectory, TorqueBoxFromNearACornerCloses) {
  Detumbling problem;  // Q = R = I: without the box V* = x^T J x (k = 1)
  problem.control_limits.type = ControlLimitType::kClip;
  problem.control_limits.lower.setConstant(-0.5);
  problem.control_limits.upper.setConstant(0.5);
  const double x0[3] = {-0.986331, 0.96584, -0.986925};
  const TrajectoryOptimum opt = OptimizeTrajectory(problem, x0, TrajectoryOptimizerOptions());
  ASSERT_TRUE(opt.success) << opt.message;
  EXPECT_TRUE(opt.converged);
  EXPECT_LE(opt.max_defect, 1e-9);
  double largest = 0;
  for (double u : opt.u) largest = std::max(largest, std::abs(u));
  EXPECT_LE(largest, 0.5 + 1e-9);
  EXPECT_GT(largest, 0.5 - 1e-6);
  // A box can only cost more than the unlimited optimum, and it binds here.
  const Eigen::Map<const Eigen::Vector3d> x(x0);
  EXPECT_GT(opt.cost, 1.01 * x.dot(problem.inertia * x));
}

// From two different start guesses the optimiser reaches the same optimum.
TEST(OptimizeTrajectory, SameOptimumFromAnotherGuess) {
  Pendulum problem;
  problem.control_limits.type = ControlLimitType::kTanh;
  const double x0[2] = {-1.2, 1.5};
  const TrajectoryOptimizerOptions options;
  const TrajectoryOptimum a = OptimizeTrajectory(problem, x0, options);
  ASSERT_TRUE(a.success) << a.message;
  // A poor guess: hold the state, no control, for the whole horizon.
  TrajectoryGuess guess;
  guess.t = {0.0, a.horizon};
  guess.x = {x0[0], x0[1], x0[0], x0[1]};
  guess.u = {0.0, 0.0};
  const TrajectoryOptimum b = OptimizeTrajectory(problem, x0, options, &guess);
  ASSERT_TRUE(b.success) << b.message;
  EXPECT_NEAR(a.cost, b.cost, 1e-6 * a.cost);
}

// The tanh-limited pendulum's optima from x0 and from a neighbour whose cost is far from x0's.
class PendulumOptima : public ::testing::Test {
 protected:
  void SetUp() override {
    problem_.control_limits.type = ControlLimitType::kTanh;
    a_ = OptimizeTrajectory(problem_, x0_, options_);
    other_ = OptimizeTrajectory(problem_, neighbour_, options_);
    ASSERT_TRUE(a_.success && a_.converged) << a_.message;
    ASSERT_TRUE(other_.success) << other_.message;
    ASSERT_GT(std::abs(a_.cost - other_.cost), 0.1 * a_.cost);
  }
  TrajectoryGuess NeighbourGuess() const { return {other_.t, other_.x, other_.u}; }

  Pendulum problem_;
  const double x0_[2] = {-1.2, 1.5};
  const double neighbour_[2] = {-0.6, 0.5};
  const TrajectoryOptimizerOptions options_;
  TrajectoryOptimum a_, other_;
};

// A guess from another start (a neighbour's optimum, as in continuation along a line) warm-starts
// the solve but does not move its start: node 0 is x0 and J_opt is x0's.
TEST_F(PendulumOptima, GuessFromAnotherStartKeepsTheStart) {
  const TrajectoryGuess guess = NeighbourGuess();
  const TrajectoryOptimum b = OptimizeTrajectory(problem_, x0_, options_, &guess);
  ASSERT_TRUE(b.success) << b.message;
  EXPECT_EQ(b.x[0], x0_[0]);
  EXPECT_EQ(b.x[1], x0_[1]);
  EXPECT_NEAR(a_.cost, b.cost, 1e-6 * a_.cost);
}

// A guess that leads to the optimum already known at x0 (here that optimum itself) stops after the
// first mesh (same_as_known, that mesh's cost). Against a different known cost the solve runs
// on, and a guess from another start converges to the same J_opt. The first mesh's optimum can
// depend on the guess where the converged one does not (from the other start's trajectory it
// differs beyond kSameFirstMeshOptimum here): the screen then saves nothing, and costs nothing.
TEST_F(PendulumOptima, KnownFirstMeshOptimumStopsThere) {
  EXPECT_FALSE(a_.same_as_known);
  // Refinement moved J: the first mesh's optimum is not the converged one.
  ASSERT_GT(std::abs(a_.first_mesh_cost - a_.cost), 1e-8 * a_.cost);
  const TrajectoryGuess own{a_.t, a_.x, a_.u};
  const TrajectoryOptimum same =
      OptimizeTrajectory(problem_, x0_, options_, &own, nullptr, &a_.first_mesh_cost);
  ASSERT_TRUE(same.success) << same.message;
  EXPECT_TRUE(same.same_as_known);
  EXPECT_FALSE(same.converged);
  EXPECT_EQ(same.refinements, 0);
  EXPECT_NEAR(same.cost, a_.first_mesh_cost, kSameFirstMeshOptimum * a_.first_mesh_cost);
  const double unknown = 1.01 * a_.first_mesh_cost;
  const TrajectoryGuess guess = NeighbourGuess();
  const TrajectoryOptimum full =
      OptimizeTrajectory(problem_, x0_, options_, &guess, nullptr, &unknown);
  ASSERT_TRUE(full.success && full.converged) << full.message;
  EXPECT_FALSE(full.same_as_known);
  EXPECT_NEAR(full.cost, a_.cost, 1e-6 * a_.cost);
}

// The square root of the tanh limit's cost: squares to ControlLaw::Cost at u = ubar tanh(q),
// and is smooth through 0 (the series branch) and far into saturation.
TEST(TanhCostRoot, SquaresToTheTanhLimitCost) {
  ControlLimits<1> limits;
  limits.type = ControlLimitType::kTanh;
  limits.lower[0] = -3;
  limits.upper[0] = 3;
  const ControlLaw<1> law(Eigen::Matrix<double, 1, 1>::Constant(2.0), limits);
  const internal::ControlCostRoot<1> root(law);
  for (double q : {-30.0, -4.0, -0.5, -0.011, -0.009, -1e-6, 0.0, 1e-7, 0.0099, 0.0101, 2.0, 25.0}) {
    double e = 0;
    root(&q, &e);
    const double u = 3 * std::tanh(q);
    const double g = law.Cost(&u);
    EXPECT_NEAR(e * e, g, 1e-12 * std::max(1.0, g)) << q;
    EXPECT_EQ(e > 0, q > 0) << q;
  }
  // Continuous across the series branch at |q| = 1e-2, in value and slope.
  using Jet = ceres::Jet<double, 1>;
  const Jet below = internal::TanhCostRoot(Jet(1e-2 - 1e-12, 0));
  const Jet above = internal::TanhCostRoot(Jet(1e-2 + 1e-12, 0));
  EXPECT_NEAR(below.a, above.a, 1e-11);  // 2e-12 apart in q, slope ~1
  EXPECT_NEAR(below.v[0], above.v[0], 1e-9);
  const Jet zero = internal::TanhCostRoot(Jet(0.0, 0));
  EXPECT_TRUE(std::isfinite(zero.v[0]));
  EXPECT_NEAR(zero.v[0], 1.0, 1e-15);
}

TEST(TrajectoryOptimizerOptions, RejectsBadValues) {
  std::string error;
  TrajectoryOptimizerOptions o;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.tolerance = 0;
  EXPECT_FALSE(o.IsValid(&error));
  o = TrajectoryOptimizerOptions();
  o.num_intervals = 1;
  EXPECT_FALSE(o.IsValid(&error));
  o = TrajectoryOptimizerOptions();
  o.horizon = std::nan("");
  EXPECT_FALSE(o.IsValid(&error));
  o = TrajectoryOptimizerOptions();
  o.max_refinements = 9;  // 2^9 times the mesh
  EXPECT_FALSE(o.IsValid(&error));
}

TEST(OptimizeTrajectory, RejectsANonFiniteStart) {
  const double x0[2] = {std::nan(""), 0};
  const TrajectoryOptimum opt =
      OptimizeTrajectory(DoubleIntegrator(), x0, TrajectoryOptimizerOptions());
  EXPECT_FALSE(opt.success);
  EXPECT_FALSE(opt.message.empty());
}

TEST(Mesh, GeometricRefineExtend) {
  const std::vector<double> t = internal::GeometricMesh(10, 20, 10);
  ASSERT_EQ(t.size(), 21u);
  EXPECT_EQ(t.front(), 0);
  EXPECT_DOUBLE_EQ(t.back(), 10);
  EXPECT_NEAR((t[20] - t[19]) / (t[1] - t[0]), 10, 1e-9);
  const std::vector<double> fine = internal::RefineMesh(t);
  ASSERT_EQ(fine.size(), 41u);
  EXPECT_DOUBLE_EQ(fine[1], 0.5 * t[1]);
  const std::vector<double> longer = internal::ExtendMesh(t, 20);
  EXPECT_DOUBLE_EQ(longer.back(), 20);
  for (size_t k = 1; k < longer.size(); ++k) EXPECT_GT(longer[k], longer[k - 1]);
}

}  // namespace
}  // namespace xtfc
