// Accuracy of the whole method against the exact solutions of Problems 1 and 2, on the held-out
// validation grid (101 x 101 over the domain, never used for training).
#include "xtfc/solver.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "tests/test_problems.h"

namespace xtfc {
namespace {

struct Outcome {
  ValueModel model;
  SolverSummary summary;
  ValidationReport validation;
  StabilityReport stability;
};

template <typename Problem>
Outcome SolveAndValidate(const Problem& problem, const SolverOptions& options) {
  Outcome out;
  EXPECT_TRUE(Solve(problem, options, &out.model, &out.summary)) << out.summary.message;
  const PointMatrix grid = ValidationPoints(problem.domain.lower, problem.domain.upper, 1);
  out.validation = Validate(problem, out.model, grid);
  out.stability = CheckStability(problem, out.model);
  EXPECT_TRUE(out.validation.has_exact_value);
  return out;
}

// The solver's machinery (warm start, policy iteration, the refinement methods) on the closed
// forms. Their values are quadratic, which the default Hessian origin constraint represents
// exactly with beta = 0 (tested below); these tests use the gradient constraint, so that the
// features have to carry V and every step has work to do.
SolverOptions Machinery() {
  SolverOptions options;
  options.model.origin_constraint = OriginConstraint::kValueAndGradient;
  options.region.type = TrainingRegion::kDomain;
  options.rollouts.starts = 0;
  return options;
}

// The targets: Problem 1 max |V - V*| <= 1e-6, max |u - u*| <= 1e-5; Problem 2 1e-8 and
// 1e-7. Measured with these defaults: 4e-12 / 2e-11 and 1e-12 / 5e-12, so the bounds leave
// >1000x for other BLAS builds, compilers and seeds.
constexpr double kP1Value = 1e-6, kP1Control = 1e-5, kP2Value = 1e-8, kP2Control = 1e-7;

TEST(Solve, DoubleIntegratorDefaults) {
  const Outcome out = SolveAndValidate(DoubleIntegrator(), Machinery());
  EXPECT_LE(out.validation.max_abs_value_error, kP1Value);
  EXPECT_LE(out.validation.max_abs_control_error, kP1Control);
  EXPECT_TRUE(out.stability.stabilising) << out.stability.message;
  EXPECT_LT(out.summary.final_cost, 1e-3 * out.summary.warm_start_cost);
  // Policy iteration met the residual tolerance, so Ceres was not set up at all.
  EXPECT_FALSE(out.summary.refined);
  EXPECT_EQ(out.summary.iterations, 0);
  EXPECT_FALSE(out.summary.refinement_note.empty());
  SolverOptions options = Machinery();
  options.residual_tolerance = 0;
  options.ceres.max_num_iterations = 2;
  const Outcome refined = SolveAndValidate(DoubleIntegrator(), options);
  EXPECT_TRUE(refined.summary.refined);
  EXPECT_LE(refined.validation.max_abs_value_error, kP1Value);
}

TEST(Solve, NonlinearDefaults) {
  const Outcome out = SolveAndValidate(Nonlinear(), Machinery());
  EXPECT_LE(out.validation.max_abs_value_error, kP2Value);
  EXPECT_LE(out.validation.max_abs_control_error, kP2Control);
  EXPECT_TRUE(out.stability.stabilising) << out.stability.message;
}

// Relative residual weights change the least squares' balance, not its solution: the exact
// value still has a zero residual everywhere, and the fit still reaches it.
TEST(Solve, RelativeWeightingReachesTheClosedForms) {
  SolverOptions options = Machinery();
  options.residual_weighting = ResidualWeighting::kRelative;
  const Outcome p1 = SolveAndValidate(DoubleIntegrator(), options);
  EXPECT_LE(p1.validation.max_abs_value_error, kP1Value);
  const Outcome p2 = SolveAndValidate(Nonlinear(), options);
  EXPECT_LE(p2.validation.max_abs_value_error, kP2Value);
  EXPECT_LE(p2.validation.max_abs_control_error, kP2Control);
}

// Every refinement method reaches the targets on its own (no policy iteration): LM in whitened
// coordinates with either Jacobian and with each of Ceres' dense and iterative solvers, dogleg,
// and LM on beta itself (whiten = false) with DENSE_QR.
TEST(Solve, EveryRefinementMethodReachesTheTargets) {
  for (int variant = 0; variant < 6; ++variant) {
    SolverOptions options = Machinery();
    options.policy_iterations = 0;
    if (variant == 1) {
      options.jacobian = JacobianType::kAutoDiff;
    } else if (variant == 2) {
      options.ceres.trust_region_strategy_type = ceres::DOGLEG;
    } else if (variant == 3) {
      options.ceres.linear_solver_type = ceres::CGNR;
    } else if (variant == 4) {
      options.ceres.linear_solver_type = ceres::DENSE_QR;
      options.ceres.dense_linear_algebra_library_type = ceres::LAPACK;
    } else if (variant == 5) {
      options.whiten = false;
      options.ceres.linear_solver_type = ceres::DENSE_QR;
    }
    const Outcome p1 = SolveAndValidate(DoubleIntegrator(), options);
    EXPECT_EQ(p1.summary.whitened, options.whiten);
    EXPECT_LE(p1.validation.max_abs_value_error, kP1Value) << variant;
    EXPECT_LE(p1.validation.max_abs_control_error, kP1Control) << variant;
    const Outcome p2 = SolveAndValidate(Nonlinear(), options);
    EXPECT_LE(p2.validation.max_abs_value_error, kP2Value) << variant;
    EXPECT_LE(p2.validation.max_abs_control_error, kP2Control) << variant;
  }
}

// Why whitening: on beta itself the normal equations square a condition number of ~1e12, and
// the Cholesky factorisation fails or stalls far from the accuracy whitening reaches.
TEST(Solve, WhiteningIsWhatMakesTheNormalEquationsWork) {
  SolverOptions options = Machinery();
  options.policy_iterations = 0;
  const Outcome whitened = SolveAndValidate(Nonlinear(), options);
  options.whiten = false;
  const Outcome raw = SolveAndValidate(Nonlinear(), options);
  EXPECT_LE(whitened.validation.max_abs_value_error, kP2Value);
  EXPECT_GT(raw.validation.max_abs_value_error, 100 * whitened.validation.max_abs_value_error);
}

// L-BFGS on the same residual blocks reaches at least the paper's accuracy (< 1e-3 and < 1e-4).
TEST(Solve, LbfgsReachesThePapersAccuracy) {
  SolverOptions options = Machinery();
  options.policy_iterations = 0;
  options.ceres.minimizer_type = ceres::LINE_SEARCH;
  options.ceres.line_search_direction_type = ceres::LBFGS;
  options.ceres.max_num_iterations = 500;
  const Outcome p1 = SolveAndValidate(DoubleIntegrator(), options);
  EXPECT_LE(p1.validation.max_abs_value_error, 1e-3);
  const Outcome p2 = SolveAndValidate(Nonlinear(), options);
  EXPECT_LE(p2.validation.max_abs_value_error, 1e-4);
  // In whitened coordinates (the default) L-BFGS meets the Gauss-Newton targets too, in tens of
  // iterations (measured: 9 and 6, to 4e-11 and 1.4e-12); on beta itself 1000 iterations end
  // near 1e-6 (measured 1.2e-6 and 4.9e-7).
  EXPECT_TRUE(p1.summary.whitened);
  EXPECT_LE(p1.validation.max_abs_value_error, kP1Value);
  EXPECT_LE(p2.validation.max_abs_value_error, kP2Value);
  EXPECT_LE(p1.summary.iterations, 100);
  EXPECT_LE(p2.summary.iterations, 100);
  options.whiten = false;
  const Outcome raw = SolveAndValidate(DoubleIntegrator(), options);
  EXPECT_GT(raw.validation.max_abs_value_error, 100 * p1.validation.max_abs_value_error);
}

// Problem 2 reaches its targets from every warm start (its LQR value is V*, so the lqr start
// alone would prove little).
TEST(Solve, NonlinearFromEveryWarmStart) {
  for (WarmStart w : {WarmStart::kQuadratic, WarmStart::kNone}) {
    SolverOptions options = Machinery();
    options.policy_iterations = 0;
    options.warm_start = w;
    const Outcome out = SolveAndValidate(Nonlinear(), options);
    EXPECT_LE(out.validation.max_abs_value_error, kP2Value) << WarmStartToString(w);
    EXPECT_LE(out.validation.max_abs_control_error, kP2Control) << WarmStartToString(w);
    EXPECT_TRUE(out.stability.stabilising);
  }
}

// From beta = 0 (u = 0: the open-loop double integrator is unstable) Gauss-Newton does not find
// the value function; the stability check must say so, and not as a false alarm.
TEST(Solve, FailureFromAZeroStartIsFlagged) {
  SolverOptions options = Machinery();
  options.warm_start = WarmStart::kNone;
  const Outcome out = SolveAndValidate(DoubleIntegrator(), options);
  EXPECT_FALSE(out.stability.stabilising);
  EXPECT_EQ(out.summary.policy_iterations, 0);  // no step from u = 0 lowered the cost
  EXPECT_FALSE(out.stability.message.empty());
  EXPECT_GT(out.validation.max_abs_value_error, 0.1);
}

// The trap itself: the stationary HJB of the double integrator is also solved by the
// anti-stabilising Riccati solution, V = x^T P_a x with A - B K_a unstable. A model fitted to it
// has a small HJB residual, and CheckStability must still reject it.
TEST(CheckStability, RejectsTheAntiStabilisingSolution) {
  const DoubleIntegrator problem;
  const Linearization lin = Linearize(problem);
  // P_a = -P(-A): substitute P = -P' in the Riccati equation of -A.
  const LqrResult mirrored = SolveLqr(-lin.a, lin.b, lin.q, lin.r);
  ASSERT_TRUE(mirrored.success);
  const Eigen::Matrix2d anti = -mirrored.p;
  ValueModelOptions model_options;
  // The Hessian constraint pins d2V/dx2(0) to the stabilising 2 P, so only the gradient
  // constraint can even represent the other branch.
  model_options.origin_constraint = OriginConstraint::kValueAndGradient;
  ValueModel model(model_options, Eigen::Vector2d(1, 1));
  const PointMatrix points = SamplePoints(Sampling::kHalton, problem.domain.lower,
                                          problem.domain.upper, 400, 3);
  Eigen::MatrixXd h(points.rows() + model.num_hidden(), model.num_hidden());
  Eigen::VectorXd target(points.rows());
  Eigen::VectorXd phi(model.num_hidden());
  for (int i = 0; i < points.rows(); ++i) {
    model.Features(points.row(i).data(), phi.data());
    h.row(i) = phi.transpose();
    const Eigen::Vector2d x = points.row(i).transpose();
    target[i] = x.dot(anti * x);
  }
  Eigen::VectorXd beta;
  std::string error;
  ASSERT_TRUE(internal::RegularizedLeastSquares(&h, target, 0.0, 1e-20, &beta, &error)) << error;
  *model.mutable_beta() = beta;
  const ValidationReport v = Validate(problem, model, ValidationPoints(problem.domain.lower,
                                                                       problem.domain.upper, 1));
  EXPECT_LT(v.max_abs_residual, 1e-4);  // an HJB solution, to the fit's accuracy
  EXPECT_GT(v.max_abs_value_error, 1.0);
  const StabilityReport st = CheckStability(problem, model);
  EXPECT_FALSE(st.stabilising);
  EXPECT_GT(st.max_real_part, 0);
}

// Policy iteration from the LQR start stays on the stabilising branch and lowers the cost; its
// steps are Gauss-Newton steps, so three reach LM's accuracy (measured 5e-12).
TEST(Solve, PolicyIterationStaysStabilising) {
  SolverOptions options = Machinery();
  options.policy_iterations = 3;
  options.ceres.max_num_iterations = 0;
  const Outcome out = SolveAndValidate(DoubleIntegrator(), options);
  EXPECT_TRUE(out.stability.stabilising);
  EXPECT_GE(out.summary.policy_iterations, 2);
  EXPECT_LT(out.summary.initial_cost, out.summary.warm_start_cost);
  EXPECT_LE(out.validation.max_abs_value_error, 1e-9);
}

// The policy-iteration steps' damping is SolverOptions::damping_floor, not Ceres' LM clamps: a
// library user who leaves options.ceres at Ceres' own min_lm_diagonal (1e-6) still gets the
// undamped steps, while a floor of 1e-6 caps the accuracy (measured: 3e-13 against 4e-7).
TEST(Solve, DampingFloorIsItsOwnOption) {
  SolverOptions options = Machinery();
  options.ceres.max_num_iterations = 0;
  const Outcome reference = SolveAndValidate(Nonlinear(), options);
  options.ceres.min_lm_diagonal = 1e-6;
  options.ceres.max_lm_diagonal = 1e32;
  const Outcome ceres_clamps = SolveAndValidate(Nonlinear(), options);
  EXPECT_EQ(ceres_clamps.model.beta(), reference.model.beta());
  EXPECT_LE(reference.validation.max_abs_value_error, kP2Value);
  options.damping_floor = 1e-6;
  const Outcome damped = SolveAndValidate(Nonlinear(), options);
  EXPECT_GT(damped.validation.max_abs_value_error,
            100 * reference.validation.max_abs_value_error);
}

// One outcome per way a solve ends, and the reports that say so.
TEST(Solve, OutcomeSaysHowTheSolveEnded) {
  ValueModel model;
  SolverSummary summary;
  // The Hessian constraint holds Problem 1's quadratic V* with beta = 0: Ceres is not needed.
  ASSERT_TRUE(Solve(DoubleIntegrator(), SolverOptions(), &model, &summary)) << summary.message;
  EXPECT_EQ(summary.outcome, SolveOutcome::kConvergedBeforeRefinement);
  EXPECT_TRUE(summary.IsSolutionUsable());

  SolverOptions options = Machinery();
  options.ceres.max_num_iterations = 0;
  ASSERT_TRUE(Solve(Nonlinear(), options, &model, &summary)) << summary.message;
  EXPECT_EQ(summary.outcome, SolveOutcome::kNotRefined);

  // Out of iterations, with nothing else to stop it.
  options = Machinery();
  options.policy_iterations = 0;
  options.residual_tolerance = 0;
  options.stall_tolerance = 0;
  options.ceres.max_num_iterations = 2;
  ASSERT_TRUE(Solve(Nonlinear(), options, &model, &summary)) << summary.message;
  EXPECT_EQ(summary.outcome, SolveOutcome::kNotConverged);
  EXPECT_NE(summary.BriefReport().find("outcome      not_converged"), std::string::npos)
      << summary.BriefReport();
  // FullReport ends with Ceres' own.
  EXPECT_NE(summary.FullReport().find("Solver Summary"), std::string::npos);

  options.ceres.max_num_iterations = 30;
  options.residual_tolerance = 1e-12;
  ASSERT_TRUE(Solve(Nonlinear(), options, &model, &summary)) << summary.message;
  EXPECT_EQ(summary.outcome, SolveOutcome::kConverged) << summary.BriefReport();

  options.num_points = -1;
  EXPECT_FALSE(Solve(Nonlinear(), options, &model, &summary));
  EXPECT_EQ(summary.outcome, SolveOutcome::kFailed);
  EXPECT_FALSE(summary.IsSolutionUsable());
}

// A policy-iteration step that does not lower the cost ends Step 1b, and the summary says so:
// from Problem 2's LQR start three steps reach the fit's floor and the fourth is rejected.
TEST(Solve, RejectedPolicyIterationStepIsReported) {
  SolverOptions options = Machinery();
  options.policy_iterations = 20;
  options.residual_tolerance = 0;
  options.ceres.max_num_iterations = 0;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(Nonlinear(), options, &model, &summary)) << summary.message;
  EXPECT_LT(summary.policy_iterations, 20) << summary.BriefReport();
  EXPECT_TRUE(summary.policy_iteration_rejected);
  EXPECT_NE(summary.BriefReport().find("(and 1 rejected)"), std::string::npos)
      << summary.BriefReport();
}

// The warm start alone: the LQR fit of Problem 1 is already V* up to the fit's error.
TEST(WarmStartFit, LqrTargetIsTheValueForALinearProblem) {
  SolverOptions options = Machinery();
  options.policy_iterations = 0;
  options.ceres.max_num_iterations = 0;
  const Outcome out = SolveAndValidate(DoubleIntegrator(), options);
  EXPECT_LT(out.summary.warm_start_fit_rms, 1e-6);
  EXPECT_LT(out.validation.max_abs_value_error, 1e-4);
}

// lambda > 0 adds lambda/2 ||beta||^2 to Ceres' cost (a NormalPrior block).
TEST(Solve, RegularizationEntersTheCost) {
  const DoubleIntegrator problem;
  SolverOptions options = Machinery();
  options.model.num_hidden = 30;
  options.num_points = 100;
  options.regularization = 1e-6;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  const PointMatrix points = SamplePoints(options.sampling, problem.domain.lower,
                                          problem.domain.upper, options.num_points,
                                          options.sampling_seed);
  const CollocationSet<2, 1> set(problem, model, points);
  const double with = internal::HjbCost(set, model, MakeControlLaw(problem), 1e-6);
  EXPECT_NEAR(summary.final_cost, with, 1e-12 * with);
  EXPECT_GT(with - internal::HjbCost(set, model, MakeControlLaw(problem), 0.0),
            0.4e-6 * model.beta().squaredNorm());
}

// From a poor start (the quadratic guess, no policy iteration) the first Gauss-Newton steps are
// rejected; the trust region must be allowed to shrink until its damping acts. With Ceres' own
// min_trust_region_radius (1e-32) LM stopped after 15 rejections with the cost unchanged (0.63)
// and max abs(V - V*) = 48; measured now: 52 iterations, 5.5e-6.
TEST(Solve, LevenbergMarquardtRecoversFromAPoorStart) {
  const Detumbling problem;
  SolverOptions options = Machinery();
  options.model.num_hidden = 150;
  options.num_points = 1000;
  options.warm_start = WarmStart::kQuadratic;
  options.policy_iterations = 0;
  options.ceres.max_num_iterations = 100;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  EXPECT_GT(summary.iterations, 15);
  EXPECT_LT(summary.final_cost, 1e-8 * summary.initial_cost);
  std::mt19937 random(5);
  std::uniform_real_distribution<double> uniform(-1, 1);
  double worst = 0, scale = 0;
  for (int k = 0; k < 2000; ++k) {
    const double x[3] = {uniform(random), uniform(random), uniform(random)};
    double exact = 0;
    ASSERT_TRUE(problem.ExactValue(x, &exact));
    worst = std::max(worst, std::abs(model.Value(x) - exact));
    scale = std::max(scale, std::abs(exact));
  }
  EXPECT_LT(worst, 1e-5 * scale);
}

TEST(Solve, RejectsBadOptionsAndProblems) {
  ValueModel model;
  SolverSummary summary;
  SolverOptions options = Machinery();
  options.num_points = -1;
  EXPECT_FALSE(Solve(DoubleIntegrator(), options, &model, &summary));
  EXPECT_NE(summary.message.find("num_points"), std::string::npos) << summary.message;
  options = Machinery();
  options.ceres.function_tolerance = std::nan("");
  EXPECT_FALSE(Solve(DoubleIntegrator(), options, &model, &summary));
  EXPECT_NE(summary.message.find("function_tolerance"), std::string::npos);
  options = Machinery();
  options.regularization = -1;
  EXPECT_FALSE(Solve(DoubleIntegrator(), options, &model, &summary));
  EXPECT_NE(summary.message.find("regularization"), std::string::npos);
  // Ceres itself would abort on these (they exist for ITERATIVE_SCHUR).
  for (const ceres::PreconditionerType p :
       {ceres::SCHUR_JACOBI, ceres::CLUSTER_JACOBI, ceres::CLUSTER_TRIDIAGONAL, ceres::SUBSET}) {
    options = Machinery();
    options.ceres.linear_solver_type = ceres::CGNR;
    options.ceres.preconditioner_type = p;
    EXPECT_FALSE(Solve(DoubleIntegrator(), options, &model, &summary));
    EXPECT_EQ(summary.message.rfind("preconditioner: cgnr takes identity or jacobi", 0), 0u)
        << summary.message;
  }
  for (const double floor : {-1.0, 1.0, std::nan("")}) {
    options = Machinery();
    options.damping_floor = floor;
    EXPECT_FALSE(Solve(DoubleIntegrator(), options, &model, &summary));
    EXPECT_NE(summary.message.find("damping_floor"), std::string::npos) << summary.message;
  }
  options = Machinery();
  options.ceres.linear_solver_type = ceres::CGNR;
  options.ceres.preconditioner_type = ceres::JACOBI;
  EXPECT_TRUE(Solve(DoubleIntegrator(), options, &model, &summary)) << summary.message;

  DoubleIntegrator problem;
  problem.control_weight(0, 0) = -1;
  EXPECT_FALSE(Solve(problem, SolverOptions(), &model, &summary));
  EXPECT_NE(summary.message.find("positive definite"), std::string::npos);
  problem = DoubleIntegrator();
  problem.domain.lower[1] = 2;
  EXPECT_FALSE(Solve(problem, SolverOptions(), &model, &summary));
  EXPECT_NE(summary.message.find("domain"), std::string::npos);
}

// The refinement's linear solver follows the neurons: the default normal equations up to
// cgnr_from_neurons, CGNR from there; a solver chosen explicitly, 0, or no whitening keep theirs.
TEST(SolverOptions, CgnrFromTheNeuronsOn) {
  const SolverOptions defaults;
  EXPECT_EQ(defaults.ForDimension(6).ceres.linear_solver_type, ceres::DENSE_NORMAL_CHOLESKY);
  EXPECT_EQ(defaults.ForDimension(10).model.num_hidden, 3000);
  EXPECT_EQ(defaults.ForDimension(10).ceres.linear_solver_type, ceres::CGNR);
  SolverOptions options;
  options.model.num_hidden = 1999;
  EXPECT_EQ(options.ForDimension(2).ceres.linear_solver_type, ceres::DENSE_NORMAL_CHOLESKY);
  options.model.num_hidden = 2000;
  EXPECT_EQ(options.ForDimension(2).ceres.linear_solver_type, ceres::CGNR);
  options.ceres.linear_solver_type = ceres::DENSE_QR;
  EXPECT_EQ(options.ForDimension(2).ceres.linear_solver_type, ceres::DENSE_QR);
  options = SolverOptions();
  options.model.num_hidden = 3000;
  options.cgnr_from_neurons = 0;
  EXPECT_EQ(options.ForDimension(2).ceres.linear_solver_type, ceres::DENSE_NORMAL_CHOLESKY);
  options.cgnr_from_neurons = 2000;
  options.whiten = false;
  EXPECT_EQ(options.ForDimension(2).ceres.linear_solver_type, ceres::DENSE_NORMAL_CHOLESKY);
  options.cgnr_from_neurons = -1;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("cgnr_from_neurons"), std::string::npos) << error;
}

// The defaults (Hessian constraint, trajectory region) on the closed forms: a quadratic V* is
// the LQR value, which the constraint holds exactly with beta = 0; a non-quadratic one
// (QuarticValue) still needs the features, and reaches it.
TEST(Solve, DefaultsOnQuadraticClosedFormsAreExact) {
  for (const Outcome& out : {SolveAndValidate(DoubleIntegrator(), SolverOptions()),
                             SolveAndValidate(Nonlinear(), SolverOptions())}) {
    EXPECT_LE(out.validation.max_abs_value_error, 1e-12);
    EXPECT_TRUE(out.stability.stabilising);
    EXPECT_LT(out.stability.hessian_mismatch, 1e-12);
  }
}

TEST(Solve, DefaultsReachANonQuadraticClosedForm) {
  const testing::QuarticValue problem;
  SolverOptions options;
  options.model.num_hidden = 200;
  options.num_points = 2000;
  const Outcome out = SolveAndValidate(problem, options);
  // Measured 1e-9 relative (and 3e-10 with 600 neurons); the bound leaves 100x.
  EXPECT_LE(out.validation.max_abs_value_error, 1e-7 * out.validation.max_abs_exact_value);
  EXPECT_TRUE(out.stability.stabilising);
}

ceres::IterationSummary Step(int iteration, bool successful, double cost, double cost_change,
                             double relative_decrease) {
  ceres::IterationSummary s;
  s.iteration = iteration;
  s.step_is_valid = true;
  s.step_is_successful = successful;
  s.cost = cost;
  s.cost_change = cost_change;
  s.relative_decrease = relative_decrease;
  return s;
}

// At the fit's floor a rejected step's predicted decrease is below the cost's rounding: the
// refinement ends there. A step rejected for being too long does not end it.
TEST(StallStop, EndsAtTheFloorNotOnALongStep) {
  internal::StallStop floor(1e-2);
  EXPECT_EQ(floor(Step(0, true, 4.5e-4, 0, 0)), ceres::SOLVER_CONTINUE);
  EXPECT_EQ(floor(Step(1, true, 6.1e-9, 4.5e-4, 1.0)), ceres::SOLVER_CONTINUE);
  // Measured on xtfc_exact6: a change of -1.97e-17 where the model predicted 1.1e-22.
  EXPECT_EQ(floor(Step(2, false, 6.09e-9, -1.97e-17, -1.82e5)),
            ceres::SOLVER_TERMINATE_SUCCESSFULLY);
  EXPECT_TRUE(floor.stalled());

  internal::StallStop far(1e-2);
  EXPECT_EQ(far(Step(0, true, 1.0, 0, 0)), ceres::SOLVER_CONTINUE);
  // The cost rose by half where the model predicted a fall of 0.6: nonlinearity, not rounding.
  EXPECT_EQ(far(Step(1, false, 1.0, -0.5, -0.8)), ceres::SOLVER_CONTINUE);
  // A tiny change that the model predicted, or more: a real (if small) step.
  EXPECT_EQ(far(Step(2, false, 1.0, -1e-9, -0.5)), ceres::SOLVER_CONTINUE);
  EXPECT_FALSE(far.stalled());
}

// Policy iteration can leave the refinement at the floor: the first accepted step then changes
// the cost by rounding, where the model predicted less still. That ends it; a small accepted
// step that the model predicted larger, or one after a rejection (the damping raised, so the
// step shortened), does not.
TEST(StallStop, EndsAtAnAcceptedStepOfRounding) {
  // Measured on xtfc_chain --oscillators=5 at 3000 x 30000: a change of 2.63e-16 on 2.62e-7,
  // 2.89e6 times the model's prediction.
  internal::StallStop floor(1e-2);
  EXPECT_EQ(floor(Step(0, true, 2.619432e-7, 0, 0)), ceres::SOLVER_CONTINUE);
  EXPECT_EQ(floor(Step(1, true, 2.619432e-7, 2.63e-16, 2.89e6)),
            ceres::SOLVER_TERMINATE_SUCCESSFULLY);
  EXPECT_TRUE(floor.stalled());

  internal::StallStop real(1e-2);
  EXPECT_EQ(real(Step(0, true, 1.0, 0, 0)), ceres::SOLVER_CONTINUE);
  // The same tiny change where the model predicted a fall of 1e-3: a short step of a real descent.
  EXPECT_EQ(real(Step(1, true, 1.0, 1e-9, 1e-6)), ceres::SOLVER_CONTINUE);
  EXPECT_EQ(real(Step(2, false, 1.0, -0.5, -0.8)), ceres::SOLVER_CONTINUE);
  // Rounding-sized and predicted so, but right after a rejection: the step was shortened.
  EXPECT_EQ(real(Step(3, true, 1.0, 1e-9, 1.0)), ceres::SOLVER_CONTINUE);
  EXPECT_FALSE(real.stalled());
}

// Left to run to the floor (no residual tolerance), the refinement does not spend the ~15
// rejections that raise the damping there: it ends at the first step it cannot verify, no less
// accurate.
TEST(Solve, NoIdleIterationsAtTheFloor) {
  // Six states, non-quadratic V*: at this size the fit's floor is far above rounding.
  const ExactFamily6 problem;
  SolverOptions options;
  options.model.num_hidden = 400;
  options.num_points = 4000;
  options.residual_tolerance = 0;
  options.region.type = TrainingRegion::kDomain;
  options.rollouts.starts = 0;
  const Outcome out = SolveAndValidate(problem, options);
  const auto& iterations = out.summary.ceres.iterations;
  ASSERT_GT(iterations.size(), 1u);
  int trailing_rejections = 0;
  for (auto it = iterations.rbegin(); it != iterations.rend() && !it->step_is_successful; ++it) {
    ++trailing_rejections;
  }
  EXPECT_LE(trailing_rejections, 1) << out.summary.FullReport();
  EXPECT_EQ(out.summary.outcome, SolveOutcome::kConverged) << out.summary.BriefReport();
  // As accurate as the refinement left to run out its iterations.
  SolverOptions idle = options;
  idle.stall_tolerance = 0;
  const Outcome all = SolveAndValidate(problem, idle);
  EXPECT_GT(all.summary.ceres.iterations.size(), iterations.size() + 5);
  EXPECT_LE(out.validation.max_abs_value_error, 1.01 * all.validation.max_abs_value_error);
}

}  // namespace
}  // namespace xtfc
