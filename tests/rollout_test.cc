// SampleRolloutCosts and the rollout fit (Step 3): realised costs against closed forms, and V
// against trajectory optimisation where no closed form exists.
#include "xtfc/rollout_costs.h"

#include <cmath>

#include "tests/test_problems.h"

namespace xtfc {
namespace {

// A model whose V is exactly s x^T P x, the LQR value scaled by s (beta = 0): its policy is the
// linear feedback u = -s K x.
ValueModel ScaledLqrValue(const DoubleIntegrator& problem, double s, Eigen::MatrixXd* p) {
  ValueModel model(ValueModelOptions(), Eigen::VectorXd::Ones(2));
  const Linearization lin = Linearize(problem);
  *p = SolveLqr(lin.a, lin.b, lin.q, lin.r).p;
  model.set_quadratic(s * *p);
  return model;
}

// The cost x^T X x of u = -G x on x' = A x + B u: (A - BG)^T X + X (A - BG) + Q + G^T R G = 0,
// solved by Kronecker products.
Eigen::MatrixXd LinearFeedbackCost(const Linearization& lin, const Eigen::MatrixXd& g) {
  const Eigen::MatrixXd a = lin.a - lin.b * g;
  const int n = static_cast<int>(a.rows());
  const Eigen::MatrixXd eye = Eigen::MatrixXd::Identity(n, n);
  Eigen::MatrixXd k(n * n, n * n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      // vec(A^T X + X A) = (I kron A^T + A^T kron I) vec(X), column-major vec.
      k.block(i * n, j * n, n, n) = eye(i, j) * a.transpose() + a(j, i) * eye;
    }
  }
  const Eigen::MatrixXd c = lin.q + g.transpose() * lin.r * g;
  const Eigen::VectorXd x =
      k.fullPivLu().solve(-Eigen::Map<const Eigen::VectorXd>(c.data(), n * n));
  return Eigen::Map<const Eigen::MatrixXd>(x.data(), n, n);
}

// The optimal policy's realised cost-to-go is V* itself; a policy with twice the optimal gain
// has its own closed-form cost x^T X x, which the data must follow (not V): the rollouts
// evaluate the policy, whatever the model claims.
TEST(RolloutCosts, RealisedCostsMatchClosedForms) {
  const DoubleIntegrator problem;
  const Linearization lin = Linearize(problem);
  RolloutOptions options;
  options.starts = 12;
  for (const double s : {1.0, 2.0}) {
    Eigen::MatrixXd p;
    const ValueModel model = ScaledLqrValue(problem, s, &p);
    const Eigen::MatrixXd gain = s * lin.r.inverse() * lin.b.transpose() * p;
    const Eigen::MatrixXd x_cost = LinearFeedbackCost(lin, gain);
    const RolloutCosts data = SampleRolloutCosts(problem, model, problem.domain.lower,
                                                 problem.domain.upper, options, 3);
    EXPECT_EQ(data.trajectories, 12);
    EXPECT_EQ(data.unsettled, 0);
    ASSERT_GT(data.costs.size(), 12 * 5);
    EXPECT_LE(data.costs.size(), 12 * options.per_trajectory);
    double worst = 0;
    for (int k = 0; k < data.costs.size(); ++k) {
      const Eigen::Vector2d x = data.points.row(k).transpose();
      worst = std::max(worst, std::abs(data.costs[k] - x.dot(x_cost * x)) / data.costs[k]);
    }
    EXPECT_LE(worst, 1e-7) << "s = " << s;
    if (s == 1.0) {
      EXPECT_LE(data.max_gap, 1e-7);
    } else {
      // V = 2 x^T P x against a realised cost between x^T P x and 2 x^T P x.
      EXPECT_GT(data.median_gap, 0.1);
    }
  }
}

// Per run the kept costs fall geometrically from the start's total to about 1e-3 of it; the
// thread count changes nothing.
TEST(RolloutCosts, SpreadAlongEachRunAndThreadIndependent) {
  const Nonlinear problem;
  Eigen::MatrixXd p;
  ValueModel model(ValueModelOptions(), Eigen::VectorXd::Ones(2));
  const Linearization lin = Linearize(problem);
  model.set_quadratic(SolveLqr(lin.a, lin.b, lin.q, lin.r).p);
  RolloutOptions options;
  options.starts = 9;
  const RolloutCosts one = SampleRolloutCosts(problem, model, problem.domain.lower,
                                              problem.domain.upper, options, 5);
  options.num_threads = 3;
  const RolloutCosts three = SampleRolloutCosts(problem, model, problem.domain.lower,
                                                problem.domain.upper, options, 5);
  EXPECT_EQ(one.points, three.points);
  EXPECT_EQ(one.costs, three.costs);
  EXPECT_EQ(one.unsettled, 0);
  ASSERT_GT(one.costs.size(), 0);
  // Within a run the costs decrease; a new run starts at a larger cost.
  int runs = 1;
  double first = one.costs[0];
  for (int k = 1; k < one.costs.size(); ++k) {
    if (one.costs[k] >= one.costs[k - 1]) {
      EXPECT_LE(one.costs[k - 1], 1.1e-3 * first);
      EXPECT_GE(one.costs[k - 1], 0.2e-3 * first);
      first = one.costs[k];
      ++runs;
    }
  }
  EXPECT_EQ(runs, 9);
}

TEST(RolloutCosts, OptionsValidation) {
  std::string error;
  RolloutOptions o;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.starts = -1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("rollout_starts"), std::string::npos);
  o = RolloutOptions();
  o.weight = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("rollout_weight"), std::string::npos);
  o = RolloutOptions();
  o.intervals = 5;
  EXPECT_FALSE(o.IsValid(&error));
  for (const double tolerance : {-1e-3, 1.0, std::nan("")}) {
    o = RolloutOptions();
    o.tolerance = tolerance;
    EXPECT_FALSE(o.IsValid(&error)) << tolerance;
    EXPECT_NE(error.find("rollout_tolerance"), std::string::npos);
  }
  SolverOptions solver;
  solver.rollouts.rounds = 0;
  EXPECT_FALSE(solver.IsValid(&error));
  EXPECT_NE(error.find("rollout_rounds"), std::string::npos);
}

// Problem 2 under |u| <= 0.5 (clipped).
Nonlinear LimitedNonlinear() {
  Nonlinear problem;
  problem.control_limits.type = ControlLimitType::kClip;
  problem.control_limits.lower.setConstant(-0.5);
  problem.control_limits.upper.setConstant(0.5);
  return problem;
}

// Problem 2 under |u| <= 0.5 has no closed form. Without the rollout fit V is off by up to 4e-3
// at these starts (an HJB residual of ~1e-3 integrated along the closed loop); with it, within
// 1e-3 of trajectory optimisation's optimum, which shares nothing with the rollouts
// but the problem.
TEST(RolloutFit, BringsVToTheOptimumUnderLimits) {
  const Nonlinear problem = LimitedNonlinear();
  SolverOptions options;
  const PointMatrix starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 10, 7);
  VerificationOptions verify;
  verify.num_threads = 2;
  double max_error[2];
  for (const int rollout_starts : {0, 200}) {
    options.rollouts.starts = rollout_starts;
    options.rollouts.num_threads = 2;
    ValueModel model;
    SolverSummary summary;
    ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
    if (rollout_starts > 0) {
      EXPECT_GE(summary.rollout_fits, 1);
      EXPECT_LT(summary.rollout_max_gap, summary.rollout_initial_max_gap);
    }
    const VerificationReport report = Verify(problem, model, starts, verify);
    ASSERT_EQ(report.summary.verified, 10);
    max_error[rollout_starts > 0] = report.summary.max_value_error;
  }
  EXPECT_LE(max_error[1], 1e-3);
  EXPECT_LT(4 * max_error[1], max_error[0]) << max_error[1] << " against " << max_error[0];
}

// The fit is skipped where V already agrees with its closed loop to the tolerance, and then
// costs one simulation: the model is the one the HJB fit left, bit for bit. The same problem
// with the tolerance at 0 is fitted, so the skip is the tolerance's doing.
TEST(RolloutFit, SkippedWhereVAgreesWithItsClosedLoop) {
  const Nonlinear problem = LimitedNonlinear();
  SolverOptions options;
  options.rollouts.num_threads = 2;
  options.rollouts.starts = 0;
  ValueModel plain;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &plain, &summary)) << summary.message;
  options.rollouts.starts = 100;
  for (const double tolerance : {0.0, 0.5}) {
    options.rollouts.tolerance = tolerance;
    ValueModel model;
    ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
    ASSERT_EQ(summary.rollout_trajectories, 100);
    ASSERT_GT(summary.rollout_initial_max_gap, 1e-4);
    if (tolerance == 0) {
      EXPECT_GE(summary.rollout_fits, 1);
      continue;
    }
    ASSERT_LT(summary.rollout_initial_max_gap, tolerance);
    ASSERT_LT(summary.rollout_initial_median_gap, 0.1 * tolerance);
    EXPECT_EQ(summary.rollout_fits, 0);
    EXPECT_EQ(summary.rollout_max_gap, summary.rollout_initial_max_gap);
    EXPECT_NE(summary.rollout_note.find("not needed"), std::string::npos) << summary.rollout_note;
    EXPECT_EQ(model.beta(), plain.beta());
  }
}

// With data, policy-iteration steps are Gauss-Newton steps of the rollout fit's whole problem
// (HJB and data rows, one LAPACK QR each), and Ceres' LM minimises the same cost: from the same
// start, either alone ends at the same cost, and both fit the data better than the start did.
TEST(RolloutFit, PolicyIterationWithDataMinimisesTheFitsCost) {
  const Nonlinear problem = LimitedNonlinear();
  SolverOptions options;
  options.rollouts.starts = 0;
  ValueModel plain;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &plain, &summary)) << summary.message;
  RolloutOptions rollouts;
  rollouts.starts = 50;
  rollouts.num_threads = 2;
  const RolloutCosts data = SampleRolloutCosts(problem, plain, problem.domain.lower,
                                               problem.domain.upper, rollouts, 3);
  ASSERT_GT(data.costs.size(), 0u);
  ASSERT_GT(data.median_gap, 1e-5);
  const PointMatrix points = SamplePoints(Sampling::kHalton, problem.domain.lower,
                                          problem.domain.upper, 2000, 5);
  double final_cost[2];
  for (const bool by_policy_iteration : {true, false}) {
    SolverOptions fit = options;
    fit.policy_iterations = by_policy_iteration ? 8 : 0;
    fit.ceres.max_num_iterations = by_policy_iteration ? 0 : 100;
    fit.stall_tolerance = 0;
    fit.residual_tolerance = 0;
    fit.ceres.function_tolerance = 1e-14;
    ValueModel model;
    ASSERT_TRUE(SolveOnPoints(problem, fit, points, problem.domain.lower, problem.domain.upper,
                              &model, &summary, &plain, &data))
        << summary.message;
    if (by_policy_iteration) {
      EXPECT_GE(summary.policy_iterations, 1);
      EXPECT_FALSE(summary.refined);
    }
    final_cost[by_policy_iteration] = summary.final_cost;
    const RolloutCosts after = SampleRolloutCosts(problem, model, problem.domain.lower,
                                                  problem.domain.upper, rollouts, 3);
    EXPECT_LT(after.median_gap, 0.1 * data.median_gap) << by_policy_iteration;
  }
  EXPECT_NEAR(final_cost[1], final_cost[0], 1e-5 * final_cost[0]);
}

}  // namespace
}  // namespace xtfc
