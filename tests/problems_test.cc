// One generic suite over every problem in tests/test_problems.h.
#include <cmath>
#include <vector>

#include "ceres/gradient_checker.h"
#include "ceres/jet.h"
#include "tests/test_problems.h"

namespace xtfc {
namespace {

template <typename Problem>
class ProblemTest : public ::testing::Test {};
TYPED_TEST_SUITE(ProblemTest, testing::AllProblems);

// The dynamics and cost instantiate for Jets (a non-generic problem fails to build here).
TYPED_TEST(ProblemTest, InstantiatesForJets) {
  using Problem = TypeParam;
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  using Jet = ceres::Jet<double, n>;
  const Problem problem;
  Jet x[n];
  for (int i = 0; i < n; ++i) x[i] = Jet(0.1 * (i + 1), i);
  Jet a[n];
  Jet b[n * m];
  problem.Drift(x, a);
  problem.InputMatrix(x, b);
  const Jet r = problem.StateCost(x);
  EXPECT_TRUE(ceres::isfinite(r));
  std::string error;
  EXPECT_TRUE(ValidateProblem(problem, &error)) << error;
}

TYPED_TEST(ProblemTest, OriginIsAnEquilibriumWithZeroCost) {
  using Problem = TypeParam;
  const Problem problem;
  double zero[Problem::kNumStates] = {};
  double a[Problem::kNumStates];
  problem.Drift(zero, a);
  for (double ai : a) EXPECT_EQ(ai, 0.0);
  EXPECT_EQ(problem.StateCost(zero), 0.0);
}

// The Jet linearisation at 0 against central differences (h = 1e-6: O(h^2) + rounding ~1e-10).
TYPED_TEST(ProblemTest, LinearizationMatchesFiniteDifferences) {
  using Problem = TypeParam;
  constexpr int n = Problem::kNumStates;
  const Problem problem;
  const Linearization lin = Linearize(problem);
  const double h = 1e-6;
  for (int c = 0; c < n; ++c) {
    double xp[n] = {}, xm[n] = {}, ap[n], am[n];
    xp[c] = h;
    xm[c] = -h;
    problem.Drift(xp, ap);
    problem.Drift(xm, am);
    for (int i = 0; i < n; ++i) EXPECT_NEAR(lin.a(i, c), (ap[i] - am[i]) / (2 * h), 1e-8);
  }
  // r(x) = x^T Q x + O(|x|^4) (every cost here is even), so r(t x) / t^2 -> x^T Q x: exact for
  // the quadratic costs up to the central-difference Hessian's rounding.
  const double t = 1e-3;
  double x[n], tx[n];
  for (int i = 0; i < n; ++i) {
    x[i] = 0.3 - 0.2 * i;
    tx[i] = t * x[i];
  }
  const Eigen::Map<const Eigen::VectorXd> xv(x, n);
  const double quadratic = xv.dot(lin.q * xv);
  EXPECT_NEAR(quadratic, problem.StateCost(tx) / (t * t), 1e-9 + 1e-5 * quadratic);
}

// The exact solution, where known, solves the HJB: the functor's core gives residual ~0 (relative
// to r). Vx of the exact V is taken by the five-point central difference, exact up to rounding
// for the polynomials of degree <= 4 that every exact V here is.
TYPED_TEST(ProblemTest, ExactValueHasZeroResidual) {
  using Problem = TypeParam;
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const Problem problem;
  const ControlLaw<m> law = MakeControlLaw(problem);
  const PointMatrix points = testing::RandomPoints(problem, 200, 3);
  double probe;
  if (!ExactValue(problem, points.row(0).data(), &probe)) {
    GTEST_SKIP() << "no exact solution";
  }
  for (int p = 0; p < points.rows(); ++p) {
    const double* x = points.row(p).data();
    double v;
    ASSERT_TRUE(ExactValue(problem, x, &v));
    double vx[n];
    const double h = 0.25;
    for (int i = 0; i < n; ++i) {
      double f[4];
      const double shifts[4] = {-2 * h, -h, h, 2 * h};
      for (int q = 0; q < 4; ++q) {
        double xs[n];
        for (int k = 0; k < n; ++k) xs[k] = x[k];
        xs[i] += shifts[q];
        ExactValue(problem, xs, &f[q]);
      }
      vx[i] = (f[0] - 8 * f[1] + 8 * f[2] - f[3]) / (12 * h);
    }
    double a[n], b[n * m], u[m], u_exact[m];
    problem.Drift(x, a);
    problem.InputMatrix(x, b);
    const double r = problem.StateCost(x);
    const double res = HjbResidual<double, n, m>(law, a, b, r, vx, u);
    EXPECT_LT(std::abs(res), 1e-12 * (1 + r)) << p;
    ASSERT_TRUE(ExactControl(problem, x, u_exact));
    for (int k = 0; k < m; ++k) EXPECT_NEAR(u[k], u_exact[k], 1e-12 * (1 + std::abs(u_exact[k])));
  }
}

// The six-state family is exact with a state-dependent B too, and quadratic at k = 0.
TEST(ExactFamily6, ExactWithStateDependentInputAndWhenQuadratic) {
  for (const auto& [quartic, variation] : {std::pair{1.0, 0.5}, std::pair{0.0, 0.0}}) {
    ExactFamily6 problem;
    problem.quartic = quartic;
    problem.input_variation = variation;
    problem.Draw(7);
    const ControlLaw<2> law = MakeControlLaw(problem);
    const PointMatrix points = testing::RandomPoints(problem, 100, 5);
    for (int p = 0; p < points.rows(); ++p) {
      const double* x = points.row(p).data();
      // Vx by Jets through ExactValue's formula: V = y + k y^2 / 4.
      using Jet = ceres::Jet<double, 6>;
      Jet xj[6];
      for (int i = 0; i < 6; ++i) xj[i] = Jet(x[i], i);
      Jet y(0.0);
      for (int i = 0; i < 6; ++i) {
        for (int j = 0; j < 6; ++j) y += xj[i] * problem.p0(i, j) * xj[j];
      }
      const Jet v = y + 0.25 * quartic * y * y;
      double exact;
      ASSERT_TRUE(problem.ExactValue(x, &exact));
      EXPECT_NEAR(v.a, exact, 1e-13 * (1 + exact));
      double a[6], b[12], u[2];
      problem.Drift(x, a);
      problem.InputMatrix(x, b);
      const double r = problem.StateCost(x);
      const double res = HjbResidual<double, 6, 2>(law, a, b, r, v.v.data(), u);
      EXPECT_LT(std::abs(res), 1e-12 * (1 + r)) << p;
      if (variation > 0) EXPECT_NE(b[0], problem.b0(0, 0));
    }
  }
}

// One link of the chain is a damped hardening Duffing oscillator driven by u; a chain is exact
// only where its construction holds (R = 1, no limit).
TEST(Chain, OneLinkIsADuffingOscillatorAndLimitsEndTheClosedForm) {
  Chain<1> duffing;
  duffing.stiffness = 2.0;
  duffing.hardening = 0.5;
  duffing.dissipation = 0.3;
  duffing.input_gain = 1.5;
  const double x[2] = {0.7, -0.4};
  double a[2], b[2];
  duffing.Drift(x, a);
  duffing.InputMatrix(x, b);
  const double spring = 2.0 * (0.7 + 0.5 * 0.7 * 0.7 * 0.7);
  EXPECT_NEAR(a[0], -0.4 - 0.3 * spring, 1e-15);
  EXPECT_NEAR(a[1], -spring - 0.3 * -0.4, 1e-15);
  EXPECT_EQ(b[0], 0.0);
  EXPECT_EQ(b[1], 1.5);
  EXPECT_NEAR(duffing.StateCost(x), 0.3 * (spring * spring + 0.16) + 0.25 * 0.6 * 0.6, 1e-15);
  double v, u;
  ASSERT_TRUE(duffing.ExactValue(x, &v));
  EXPECT_NEAR(v, 0.08 + 2.0 * (0.245 + 0.125 * std::pow(0.7, 4)), 1e-15);
  ASSERT_TRUE(duffing.ExactControl(x, &u));
  EXPECT_NEAR(u, 0.3, 1e-15);

  Chain<3> chain;
  chain.control_limits.type = ControlLimitType::kClip;
  chain.control_limits.lower.setConstant(-0.5);
  chain.control_limits.upper.setConstant(0.5);
  const double y[6] = {0.1, 0.2, 0.3, 0.4, 0.5, 0.6};
  EXPECT_FALSE(chain.ExactValue(y, &v));
  chain.control_limits.type = ControlLimitType::kNone;
  chain.control_weight(0, 0) = 2.0;
  EXPECT_FALSE(chain.ExactValue(y, &v));
}

// Both cost functions: the autodiff one against Ceres' numeric derivatives, and the structured
// one against the autodiff one (1e-10 relative: both are exact up to rounding).
TYPED_TEST(ProblemTest, ResidualJacobians) {
  using Problem = TypeParam;
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const Problem problem;
  const ValueModel model = testing::RandomModel(problem, 70, 21);
  const PointMatrix points = testing::RandomPoints(problem, 20, 8);
  const CollocationSet<n, m> set(problem, model, points);
  const ControlLaw<m> law = MakeControlLaw(problem);
  const int num_hidden = model.num_hidden();
  const double* parameters[] = {model.beta().data()};
  ceres::NumericDiffOptions numeric;
  for (int i = 0; i < set.num_points(); ++i) {
    std::unique_ptr<ceres::CostFunction> autodiff(MakeAutoDiffHjbCost(&set, &model, &law, i));
    HjbCostFunction<n, m> structured(&set, &model, &law, i);
    const ceres::GradientChecker checker(
        autodiff.get(), static_cast<const std::vector<const ceres::Manifold*>*>(nullptr), numeric);
    ceres::GradientChecker::ProbeResults results;
    EXPECT_TRUE(checker.Probe(parameters, 1e-7, &results)) << results.error_log;

    double res_a, res_s;
    std::vector<double> jac_a(num_hidden), jac_s(num_hidden);
    double* ja[] = {jac_a.data()};
    double* js[] = {jac_s.data()};
    ASSERT_TRUE(autodiff->Evaluate(parameters, &res_a, ja));
    ASSERT_TRUE(structured.Evaluate(parameters, &res_s, js));
    EXPECT_NEAR(res_a, res_s, 1e-10 * std::max(1.0, std::abs(res_a)));
    const Eigen::Map<Eigen::VectorXd> va(jac_a.data(), num_hidden), vs(jac_s.data(), num_hidden);
    EXPECT_LT((va - vs).norm(), 1e-10 * va.norm());
  }
}

// Same seed and settings, same beta, bit for bit.
TYPED_TEST(ProblemTest, SameSeedSameBeta) {
  using Problem = TypeParam;
  const Problem problem;
  SolverOptions options;
  options.model.num_hidden = 40;
  options.num_points = 100;
  options.ceres.max_num_iterations = 5;
  // Every step runs, the closed-loop ones (the training region, and the rollout fit where the
  // HJB does not already hold) on a few starts: their draws are seeded too.
  options.region.starts = 6;
  options.rollouts.starts = 6;
  // With the default Hessian constraint the quadratic closed forms need beta = 0 whatever the
  // seed; the gradient constraint makes the features, and so the seed, matter.
  options.model.origin_constraint = OriginConstraint::kValueAndGradient;
  ValueModel a, b;
  SolverSummary sa, sb;
  ASSERT_TRUE(Solve(problem, options, &a, &sa)) << sa.message;
  ASSERT_TRUE(Solve(problem, options, &b, &sb)) << sb.message;
  EXPECT_GT(sa.region_trajectories, 0);
  EXPECT_EQ(a.beta(), b.beta());
  options.model.seed += 1;
  ASSERT_TRUE(Solve(problem, options, &b, &sb));
  EXPECT_NE(a.beta(), b.beta());
}

// A rotation about one fixed axis e by theta(t) has s = tan(theta / 4) e and w = theta' e, so
// s' = (1 + tan^2(theta / 4)) theta' / 4 e: the kinematics at s = t e, w = c e must give
// (1 + t^2) c / 4 e; and a rotation about a principal axis has no gyroscopic torque.
TEST(Attitude, KinematicsOfARotationAboutOneAxis) {
  Attitude problem;
  problem.inertia = Eigen::Vector3d(20, 17, 15).asDiagonal();
  problem.UpdateInverse();
  const Eigen::Vector3d e = Eigen::Vector3d(1, -2, 2) / 3;
  const double t = 0.4, c = 0.3;
  double x[6], a[6];
  for (int i = 0; i < 3; ++i) {
    x[i] = t * e[i];
    x[3 + i] = c * e[i];
  }
  problem.Drift(x, a);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(a[i], 0.25 * (1 + t * t) * c * e[i], 1e-15);
  const double principal[6] = {0.1, 0.2, -0.1, 0, 0.5, 0};
  problem.Drift(principal, a);
  for (int i = 3; i < 6; ++i) EXPECT_NEAR(a[i], 0, 1e-15);
  // Off a principal axis the body rates precess: w' = -J^-1 (w cross J w).
  const double general[6] = {0, 0, 0, 0.1, 0.2, 0.3};
  problem.Drift(general, a);
  EXPECT_NEAR(a[3], -(0.2 * 15 * 0.3 - 0.3 * 17 * 0.2) / 20, 1e-15);
}

}  // namespace
}  // namespace xtfc
