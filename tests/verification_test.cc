// Verify(): V and the closed loops against trajectory optimisation, on cases whose outcome is
// known by construction.
#include "xtfc/verification.h"

#include <cmath>
#include <random>

#include "xtfc/assessment.h"

#include "tests/test_problems.h"

namespace xtfc {
namespace {

using testing::ScaledLqrValue;

// The double integrator's V* is the LQR value: the exact model verifies to the optimiser's
// accuracy, and its closed loop is the optimal (and the LQR) one.
TEST(Verify, ExactModelVerifies) {
  const DoubleIntegrator problem;
  const PointMatrix starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 6, 2);
  const VerificationReport report =
      Verify(problem, ScaledLqrValue(problem, 1.0), starts, VerificationOptions());
  const VerificationSummary& s = report.summary;
  EXPECT_EQ(s.starts, 6);
  EXPECT_EQ(s.verified, 6);
  EXPECT_EQ(s.optimizer_failures, 0);
  // The optimiser's error on closed forms is 2e-9..4e-8 relative; 1e-6 is the bound.
  EXPECT_LE(s.max_value_error, 1e-6);
  EXPECT_LE(std::abs(s.max_learned_gap), 1e-6);
  EXPECT_LE(std::abs(s.max_lqr_gap), 1e-6);
  EXPECT_EQ(s.learned_worse_than_lqr, 0);
  EXPECT_EQ(s.learned_not_converged, 0);
  // One optimum (a convex problem): both solves agree.
  EXPECT_EQ(s.two_optima, 0);
  EXPECT_EQ(s.reoptimized, 0);
  for (const StartVerification& v : report.starts) {
    EXPECT_TRUE(v.optimizer_converged);
    EXPECT_TRUE(v.learned_converged);
    EXPECT_GT(v.j_opt, 0);
  }
}

// V = 2 x^T P x: twice the optimum, and a closed loop with twice the LQR gain, which costs more
// than the LQR (optimal here) from every start.
TEST(Verify, WrongModelIsCaught) {
  const DoubleIntegrator problem;
  const PointMatrix starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 5, 2);
  const VerificationReport report =
      Verify(problem, ScaledLqrValue(problem, 2.0), starts, VerificationOptions());
  const VerificationSummary& s = report.summary;
  EXPECT_EQ(s.verified, 5);
  EXPECT_NEAR(s.median_value_error, 1.0, 1e-6);
  EXPECT_NEAR(s.max_value_error, 1.0, 1e-6);
  EXPECT_GT(s.median_learned_gap, 1e-3);
  EXPECT_EQ(s.learned_worse_than_lqr, 5);
  EXPECT_GT(s.max_excess_over_lqr, 1e-3);
  EXPECT_GE(s.worst_value_start, 0);
  EXPECT_LT(s.worst_excess_start, 5);
}

// Each start is independent: the thread count changes nothing, bit for bit.
TEST(Verify, ThreadsDoNotChangeResults) {
  Pendulum problem;
  problem.control_limits.type = ControlLimitType::kTanh;
  const ValueModel model = ScaledLqrValue(problem, 1.0);
  const PointMatrix starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 4, 2);
  VerificationOptions one, two;
  two.num_threads = 2;
  const VerificationReport a = Verify(problem, model, starts, one);
  const VerificationReport b = Verify(problem, model, starts, two);
  ASSERT_EQ(a.starts.size(), b.starts.size());
  for (size_t k = 0; k < a.starts.size(); ++k) {
    EXPECT_EQ(a.starts[k].j_opt, b.starts[k].j_opt);
    EXPECT_EQ(a.starts[k].j_learned, b.starts[k].j_learned);
    EXPECT_EQ(a.starts[k].value_error, b.starts[k].value_error);
  }
}

// A closed loop that did not converge counts as worse than the LQR; a NaN keeps the maximum NaN.
TEST(Verify, SummaryCountsFailuresAndKeepsNaN) {
  std::vector<StartVerification> starts(3);
  for (StartVerification& v : starts) {
    v.optimizer_success = v.optimizer_converged = v.learned_converged = true;
    v.j_opt = 1;
    v.j_opt_error = 1e-8;
    v.value_error = 1e-4;
    v.j_learned = v.j_lqr = 1.1;
    v.learned_gap = v.lqr_gap = 0.1;
  }
  starts[1].learned_converged = false;
  starts[1].j_learned = 5;  // not converged: counted as worse, but its cost is no excess
  starts[2].value_error = std::nan("");
  starts[2].optimizer_converged = true;
  starts[2].j_learned = 1.21;
  StartVerification failed;
  failed.optimizer_message = "x";
  starts.push_back(failed);
  VerificationSummary s = internal::Summarize(starts);
  EXPECT_EQ(s.starts, 4);
  EXPECT_EQ(s.verified, 3);
  EXPECT_EQ(s.optimizer_failures, 1);
  EXPECT_EQ(s.learned_not_converged, 1);
  EXPECT_EQ(s.learned_worse_than_lqr, 2);
  EXPECT_TRUE(std::isnan(s.max_value_error));
  EXPECT_EQ(s.worst_value_start, 2);
  EXPECT_NEAR(s.max_excess_over_lqr, 0.1, 1e-12);
  EXPECT_EQ(s.worst_excess_start, 2);
  // Finite errors: the largest, the first of equals.
  starts[2].value_error = 1e-5;
  starts[2].j_learned = 1.1;
  s = internal::Summarize(starts);
  EXPECT_EQ(s.worst_value_start, 0);
  EXPECT_EQ(s.max_excess_over_lqr, 0);
  starts[1].value_error = 3e-4;
  EXPECT_EQ(internal::Summarize(starts).worst_value_start, 1);
}

// Detumbling with Q = diag(1, 2, 3) has a Maxwell set: at this start two families of optimal
// trajectories nearly tie, and the optimiser's LQR guess converges (mesh and horizon) to the
// higher one, 1.3e-3 above the other. The learned closed loop's trajectory leads to the lower, and
// Verify must keep it and report the higher as the other optimum. The learned loop costs more than
// either optimum here, so the rule of learned_guess = false (a second solve only where the loop
// beats J_opt) would have kept the higher.
TEST(Verify, FindsTheLowerOptimumNearAMaxwellSet) {
  Detumbling problem;
  problem.state_weight = Eigen::Vector3d(1, 2, 3);
  problem.domain.lower = -Eigen::Vector3d::Ones();
  problem.domain.upper = Eigen::Vector3d::Ones();
  SolverOptions options;
  options.model.num_hidden = 200;
  options.model.weight_scale = 2;
  options.num_points = 2000;
  options.residual_weighting = ResidualWeighting::kRelative;
  options.ceres.linear_solver_type = ceres::CGNR;
  options.region.type = TrainingRegion::kDomain;
  options.rollouts.starts = 0;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  PointMatrix start(1, 3);
  start << -0.72, 0.9375, 0.9728;
  VerificationOptions verify;
  verify.optimizer.tolerance = 1e-4;  // a tenth of the gap between the two optima
  const StartVerification v = Verify(problem, model, start, verify).starts[0];
  ASSERT_TRUE(v.optimizer_success && v.optimizer_converged) << v.optimizer_message;
  EXPECT_TRUE(v.reoptimized);
  EXPECT_GT(v.other_optimum, v.j_opt * (1 + 1e-3));
  EXPECT_GT(v.j_learned, v.other_optimum);
  EXPECT_EQ(internal::Summarize({v}).two_optima, 1);
}

// The same Maxwell start without the learned loop's guess: from the LQR guess it converges to
// the higher optimum, and continuation from its neighbour at x1 = -0.73, whose LQR guess reaches
// the lower family, must find the lower one. The model (the LQR value) plays no part in J_opt.
TEST(Verify, ContinuationFromANeighbourFindsTheLowerOptimum) {
  Detumbling problem;
  problem.state_weight = Eigen::Vector3d(1, 2, 3);
  PointMatrix starts(2, 3);
  starts << -0.73, 0.9375, 0.9728,
            -0.72, 0.9375, 0.9728;
  VerificationOptions verify;
  verify.optimizer.tolerance = 1e-4;
  verify.learned_guess = false;
  verify.num_threads = 2;
  verify.neighbours = 1;
  const VerificationReport report =
      Verify(problem, ScaledLqrValue(problem, 1.0), starts, verify);
  const StartVerification& v = report.starts[1];
  ASSERT_TRUE(v.optimizer_success && v.optimizer_converged) << v.optimizer_message;
  EXPECT_FALSE(report.starts[0].continued);
  EXPECT_TRUE(v.continued);
  EXPECT_FALSE(v.reoptimized);
  // The first pass's optimum, which continuation replaced, is the other.
  EXPECT_GT(v.other_optimum, v.j_opt * (1 + 1e-3));
  EXPECT_NEAR(v.value_error, std::abs(v.value - v.j_opt) / v.j_opt, 1e-15);
  EXPECT_EQ(report.summary.continued, 1);
  EXPECT_EQ(report.summary.two_optima, 1);
}

TEST(NearestStarts, ByDistanceInUnitsOfEachAxisRange) {
  PointMatrix starts(4, 2);
  // x2's range is 100 times x1's: (0, 0)'s nearest is (0, 10), a tenth of x2's range away, not
  // (0.5, 0), half of x1's.
  starts << 0, 0,
            0.5, 0,
            0, 10,
            1, 100;
  const std::vector<std::vector<int>> near = internal::NearestStarts(starts, 2);
  EXPECT_EQ(near[0], (std::vector<int>{2, 1}));
  EXPECT_EQ(near[3], (std::vector<int>{1, 2}));
  EXPECT_EQ(internal::NearestStarts(starts, 10)[2].size(), 3u);
  VerificationOptions options;
  std::string error;
  options.neighbours = -1;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("neighbours"), std::string::npos);
}

// A verification report whose J_opt at each start is truth's V (the optimiser's part is not
// under test here), with the trained model's V beside it.
VerificationReport ReportOf(const ValueModel& truth, const ValueModel& model,
                            const PointMatrix& starts) {
  VerificationReport report;
  for (int r = 0; r < starts.rows(); ++r) {
    StartVerification v;
    v.x0 = starts.row(r).transpose();
    v.optimizer_success = v.optimizer_converged = true;
    v.j_opt = truth.Value(v.x0.data());
    CHECK(v.x0.isZero() || v.j_opt > 0);
    v.value = model.Value(v.x0.data());
    v.value_error = std::abs(v.value - v.j_opt) / v.j_opt;
    report.starts.push_back(v);
  }
  report.summary = internal::Summarize(report.starts);
  return report;
}

// Two states, 40 features, V = x^T x + phi . beta: the model and the truth share the features.
ValueModel FeatureModel(double beta_scale, uint64_t beta_seed) {
  ValueModelOptions options;
  options.num_hidden = 40;
  options.weight_scale = 1;
  options.seed = 3;
  ValueModel model(options, Eigen::VectorXd::Ones(2));
  model.set_quadratic(Eigen::Matrix2d::Identity());
  std::mt19937_64 random(beta_seed);
  std::uniform_real_distribution<double> uniform(-1, 1);
  Eigen::VectorXd& beta = *model.mutable_beta();
  for (int j = 0; j < model.num_hidden(); ++j) beta[j] = beta_scale * uniform(random);
  return model;
}

// Where J_opt is in the basis' span the refit finds it at starts it never saw, however far the
// trained model is off: the diagnostic says the training, not the basis, limits V.
TEST(FitBasisToOptimum, FindsAValueTheBasisHolds) {
  const ValueModel truth = FeatureModel(0.1, 5);
  const ValueModel trained = FeatureModel(0.0, 5);  // beta = 0: V = x^T x
  const PointMatrix starts =
      SpreadPoints(Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, 1), 200, 4);
  const VerificationReport report = ReportOf(truth, trained, starts);
  const BasisFitReport fit = FitBasisToOptimum(trained, report);
  ASSERT_TRUE(fit.success) << fit.message;
  EXPECT_EQ(fit.fitted + fit.held_out, 200);
  EXPECT_EQ(fit.held_out, 50);
  EXPECT_LE(fit.refit.fitted_max, 1e-6);
  EXPECT_LE(fit.refit.held_out_max, 1e-6);
  EXPECT_GE(fit.model_median, 1e-3);
  EXPECT_GT(fit.refit.damping, 0);
  EXPECT_EQ(fit.refit.num_hidden, 40);
  EXPECT_TRUE(fit.sizes.empty());
}

// Where J_opt is not in the span (a ripple far finer than the features) the refit is no better
// at held-out starts than the ripple's size: the basis limits V.
TEST(FitBasisToOptimum, DoesNotFitWhatTheBasisCannotHold) {
  const ValueModel trained = FeatureModel(0.0, 5);
  const PointMatrix starts =
      SpreadPoints(Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, 1), 200, 4);
  VerificationReport report = ReportOf(trained, trained, starts);
  for (StartVerification& v : report.starts) {
    v.j_opt *= 1 + 0.01 * std::sin(40 * v.x0[0]) * std::sin(40 * v.x0[1]);
  }
  const BasisFitReport fit = FitBasisToOptimum(trained, report);
  ASSERT_TRUE(fit.success) << fit.message;
  EXPECT_GE(fit.refit.held_out_median, 1e-3);
  EXPECT_LE(fit.refit.held_out_max, 0.03);
}

// The held-out starts are a seeded draw: the same seed gives the same fit; unverified starts and
// x0 = 0 (no relative error) take no part; too few starts is a reason, not a fit.
TEST(FitBasisToOptimum, SplitsBySeedAndUsesVerifiedStartsOnly) {
  const ValueModel truth = FeatureModel(0.1, 5);
  const ValueModel trained = FeatureModel(0.0, 5);
  PointMatrix starts = SpreadPoints(Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, 1), 41, 4);
  starts.row(40).setZero();
  VerificationReport report = ReportOf(truth, trained, starts);
  report.starts[40].j_opt = 0;
  report.starts[0].optimizer_converged = false;
  BasisFitOptions options;
  options.seed = 1;
  const BasisFitReport a = FitBasisToOptimum(trained, report, options);
  const BasisFitReport b = FitBasisToOptimum(trained, report, options);
  ASSERT_TRUE(a.success) << a.message;
  EXPECT_EQ(a.fitted + a.held_out, 39);
  EXPECT_EQ(a.held_out, 9);
  EXPECT_EQ(a.refit.held_out_max, b.refit.held_out_max);
  EXPECT_EQ(a.model_median, b.model_median);
  options.seed = 2;
  const BasisFitReport c = FitBasisToOptimum(trained, report, options);
  ASSERT_TRUE(c.success) << c.message;
  EXPECT_NE(a.model_median, c.model_median);

  report.starts.resize(4);  // one of them unconverged: three usable
  const BasisFitReport few = FitBasisToOptimum(trained, report, options);
  EXPECT_FALSE(few.success);
  EXPECT_NE(few.message.find("at least 4"), std::string::npos) << few.message;
  options.holdout_every = 1;
  EXPECT_FALSE(FitBasisToOptimum(trained, report, options).success);
}

// Fresh bases of other sizes, refitted on the same split: a smooth non-quadratic J_opt that 10
// features hold loosely, 80 closely, at starts none of them saw; the same seed draws the same
// bases; bad sizes or a missing domain are reasons.
TEST(FitBasisToOptimum, RefitsFreshBasesOfOtherSizes) {
  const ValueModel trained = FeatureModel(0.0, 5);  // V = x^T x
  const PointMatrix starts =
      SpreadPoints(Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, 1), 400, 4);
  VerificationReport report = ReportOf(trained, trained, starts);
  for (StartVerification& v : report.starts) {
    // x^T x at the origin, as the features' pinned Hessian has it.
    v.j_opt *= 1 + 0.5 * (1 - std::cos(1.3 * v.x0[0] + 0.7 * v.x0[1])) +
               0.3 * std::sin(2 * v.x0[1]);
    v.value_error = std::abs(v.value - v.j_opt) / v.j_opt;
  }
  BasisFitOptions options;
  options.seed = 3;
  options.sizes = {10, 80};
  options.lower = Eigen::Vector2d(-1, -1);
  options.upper = Eigen::Vector2d(1, 1);
  const BasisFitReport fit = FitBasisToOptimum(trained, report, options);
  ASSERT_TRUE(fit.success) << fit.message;
  ASSERT_EQ(fit.sizes.size(), 2u);
  for (const BasisRefit& size : fit.sizes) ASSERT_TRUE(size.success) << size.message;
  EXPECT_EQ(fit.sizes[0].num_hidden, 10);
  EXPECT_EQ(fit.sizes[1].num_hidden, 80);
  // The model's own 40 features sit between the two.
  EXPECT_LT(fit.sizes[1].held_out_max, fit.refit.held_out_max);
  EXPECT_LT(fit.refit.held_out_max, fit.sizes[0].held_out_max);
  EXPECT_LT(fit.sizes[1].held_out_max, 0.1 * fit.sizes[0].held_out_max);
  EXPECT_LE(fit.sizes[1].held_out_median, 1e-5);
  const BasisFitReport again = FitBasisToOptimum(trained, report, options);
  EXPECT_EQ(again.sizes[1].held_out_max, fit.sizes[1].held_out_max);
  // The size list does not change the model's own refit.
  BasisFitOptions own = options;
  own.sizes.clear();
  EXPECT_EQ(FitBasisToOptimum(trained, report, own).refit.held_out_max, fit.refit.held_out_max);

  BasisFitOptions bad = options;
  bad.sizes = {0};
  EXPECT_FALSE(FitBasisToOptimum(trained, report, bad).success);
  bad.sizes = {kMaxBasisSize + 1};
  EXPECT_NE(FitBasisToOptimum(trained, report, bad).message.find("sizes must be in"),
            std::string::npos);
  bad = options;
  bad.upper = bad.lower;
  EXPECT_NE(FitBasisToOptimum(trained, report, bad).message.find("the model's domain"),
            std::string::npos);
  bad = options;
  bad.lower = bad.upper = Eigen::Vector3d(1, 1, 1);
  bad.lower *= -1;
  EXPECT_NE(FitBasisToOptimum(trained, report, bad).message.find("the domain has 3 states"),
            std::string::npos);
}

TEST(VerificationOptions, RejectsBadValues) {
  std::string error;
  VerificationOptions o;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.num_threads = 0;
  EXPECT_FALSE(o.IsValid(&error));
  o = VerificationOptions();
  o.substeps = 1;
  EXPECT_FALSE(o.IsValid(&error));
  o = VerificationOptions();
  o.optimizer.tolerance = 2;
  EXPECT_FALSE(o.IsValid(&error));
}

// Assess() is its parts, run once: the same numbers as Validate, CheckStability, RunMonteCarlo,
// SublevelSet and Verify called one by one, on a solved Problem 2 (exact V*), where each is also
// right.
TEST(Assess, IsItsPartsAndJudgesASolvedProblem) {
  const Nonlinear problem;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, SolverOptions(), &model, &summary)) << summary.message;
  AssessmentOptions options;
  options.closed_loop_starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 3, 4);
  options.simulation.horizon = 10;
  options.verify_starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 2, 5);
  const Assessment a = Assess(problem, model, options);

  const PointMatrix points = ValidationPoints(problem.domain.lower, problem.domain.upper, 1);
  EXPECT_EQ(a.validation_points, points);
  Eigen::MatrixXd values;
  const ValidationReport v = Validate(problem, model, points, &values);
  EXPECT_EQ(a.validation.max_abs_value_error, v.max_abs_value_error);
  EXPECT_EQ(a.validation.max_abs_residual, v.max_abs_residual);
  EXPECT_EQ(a.validation_values, values);
  EXPECT_GT(a.state_cost_rms, 0);
  EXPECT_EQ(a.stability.stabilising, CheckStability(problem, model).stabilising);
  const MonteCarloResult loop =
      RunMonteCarlo(problem, model, options.closed_loop_starts, options.simulation);
  EXPECT_EQ(a.closed_loop.report.trajectories, 3);
  EXPECT_EQ(a.closed_loop.report.median_cost_gap, loop.report.median_cost_gap);
  const SublevelReport sublevel =
      SublevelSet(problem, model, problem.domain.lower, problem.domain.upper, points);
  EXPECT_EQ(a.sublevel.level, sublevel.level);
  EXPECT_EQ(a.sublevel.not_decreasing, 0);
  const VerificationReport verified =
      Verify(problem, model, options.verify_starts, options.verification);
  EXPECT_EQ(a.verification.summary.verified, 2);
  EXPECT_EQ(a.verification.summary.max_value_error, verified.summary.max_value_error);

  // And the model is right by each check.
  EXPECT_LE(a.validation.max_abs_value_error / a.validation.max_abs_exact_value, 1e-6);
  EXPECT_TRUE(a.stability.stabilising);
  EXPECT_EQ(a.closed_loop.report.converged_fraction, 1.0);
  EXPECT_LE(a.verification.summary.max_value_error, 1e-6);

  // Without starts nothing is simulated or verified; without the sublevel set it is not sought.
  AssessmentOptions bare;
  bare.sublevel_set = false;
  const Assessment b = Assess(problem, model, bare);
  EXPECT_EQ(b.closed_loop.report.trajectories, 0);
  EXPECT_EQ(b.verification.summary.starts, 0);
  EXPECT_EQ(b.sublevel.domain_points, 0);
  EXPECT_EQ(b.validation.max_abs_value_error, v.max_abs_value_error);
}

// A run solves the LQR once: Solve's summary carries the problem's, and the checks given it
// agree with the checks that solve their own, and use the one given rather than solving again.
TEST(Assess, UsesTheRunsLqr) {
  const Nonlinear problem;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, SolverOptions(), &model, &summary)) << summary.message;
  const LqrResult own = SolveLqr(problem);
  ASSERT_TRUE(summary.lqr.success) << summary.lqr.message;
  EXPECT_EQ(summary.lqr.p, own.p);
  EXPECT_EQ(summary.lqr.p_root, own.p_root);
  EXPECT_GT(summary.lqr.slowest_rate, 0);

  AssessmentOptions options;
  options.closed_loop_starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 2, 4);
  options.simulation.horizon = 10;
  options.verify_starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 2, 5);
  options.sublevel_set = false;
  const Assessment solved_here = Assess(problem, model, options);
  const Assessment given = Assess(problem, model, options, &summary.lqr);
  EXPECT_EQ(given.stability.hessian_mismatch, solved_here.stability.hessian_mismatch);
  EXPECT_EQ(given.closed_loop.report.mean_cost_ratio_vs_lqr,
            solved_here.closed_loop.report.mean_cost_ratio_vs_lqr);
  EXPECT_EQ(given.verification.summary.max_value_error,
            solved_here.verification.summary.max_value_error);

  LqrResult none;
  none.message = "withheld by the test";
  const Assessment without = Assess(problem, model, options, &none);
  EXPECT_FALSE(without.stability.lqr_available);
  EXPECT_EQ(without.closed_loop.lqr.size(), 0u);
  EXPECT_EQ(without.verification.summary.verified, 0);
  EXPECT_EQ(without.verification.starts[0].optimizer_message, "LQR: withheld by the test");
}

}  // namespace
}  // namespace xtfc
