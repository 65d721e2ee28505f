// Learning the value function: the paper's Algorithm 1 with Ceres in place of Adam.
//
//   Step 1, warm start (WarmStartFit): beta = argmin ||H beta - T||^2 + mu ||beta||^2 by dense
//           QR, H_ij = phi_j(x_i), T_i = V0(x_i) with V0 = x^T Q x (the paper, eq. 18; Q the
//           quadratic part of r) or the LQR value x^T P x of the linearisation (lqr.h).
//   Step 1b, policy iteration (PolicyIterationStep, options.policy_iterations, default 3): with
//           u fixed to the current policy the residual is linear in beta; each step solves that
//           linear least-squares problem by dense QR. From a stabilising start every iterate stays
//           stabilising (the Kleinman / Newton iteration on the HJB); a step is kept only if it
//           lowers the cost.
//   Step 2, refinement (Refine): Ceres minimises 1/2 [(1/M) sum_i res(x_i)^2 + lambda ||beta||^2]
//           with one residual block per collocation point (hjb_residual.h) and, for lambda > 0,
//           a ceres::NormalPrior block. Levenberg-Marquardt, dogleg and the line-search
//           methods (L-BFGS, ...) are choices of options.ceres on the same ceres::Problem.
//
//   xtfc::SolverOptions options;                      // xtfc's defaults
//   options.ceres.minimizer_type = ceres::LINE_SEARCH;
//   xtfc::ValueModel model;
//   xtfc::SolverSummary summary;
//   if (!xtfc::Solve(problem, options, &model, &summary)) LOG(ERROR) << summary.message;
//   std::cout << summary.BriefReport();

#ifndef XTFC_SOLVER_H_
#define XTFC_SOLVER_H_

#include <chrono>
#include <cmath>
#include <cstdint>
#include <iomanip>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "ceres/iteration_callback.h"
#include "ceres/normal_prior.h"
#include "ceres/problem.h"
#include "ceres/solver.h"
#include "xtfc/hjb_residual.h"
#include "xtfc/lqr.h"
#include "xtfc/problem.h"
#include "xtfc/rollout_costs.h"
#include "xtfc/sampling.h"
#include "xtfc/training_region.h"
#include "xtfc/validation.h"
#include "xtfc/value_model.h"
#include "xtfc/whitening.h"

namespace xtfc {

enum class WarmStart {
  kNone,       // beta = 0
  kQuadratic,  // V0 = x^T Q x, the paper
  kLqr,        // V0 = x^T P x
};

// "none", "quadratic" or "lqr" (case-insensitive).
bool StringToWarmStart(std::string value, WarmStart* warm_start);
const char* WarmStartToString(WarmStart warm_start);

// The collocation points a problem of num_states states gets where SolverOptions leaves
// num_points at 0: 400 up to two states, ten per neuron above (README, "Defaults that follow the
// dimension").
int DefaultNumPoints(int num_states);

struct SolverOptions {
  // Sets options.ceres to xtfc's defaults (see solver_options.cc for why each differs from
  // Ceres' own).
  SolverOptions();

  ValueModelOptions model;

  // Collocation points M and their distribution; sampling_seed seeds the random ones. 0:
  // DefaultNumPoints(n).
  int num_points = 0;
  Sampling sampling = Sampling::kHalton;
  uint64_t sampling_seed = 2;

  // Step 1. warm_start_regularization is the Tikhonov weight of the fit relative to the
  // features' column norms: it keeps the nearly collinear random features' least-squares
  // problem well posed; raise it if the fit's beta grows large.
  WarmStart warm_start = WarmStart::kLqr;
  double warm_start_regularization = 1e-12;

  // Step 1b: policy-iteration steps before the refinement (0 = none). Each is one dense QR
  // solve (LAPACK), much cheaper than a Ceres iteration on large problems, and from the LQR
  // start three reach the refinement's accuracy; the refinement then only confirms it.
  int policy_iterations = 3;
  // The damping of those steps and of the whitening's QR, relative to unit feature columns
  // (the Tikhonov rows sqrt(damping_floor) I). The random-feature Jacobian is numerically rank
  // deficient and V* sits in its small singular directions, so any damping above ~1e-20 caps
  // the accuracy; in [0, 1). The refinement's own LM damping is Ceres'
  // (ceres.min_lm_diagonal, ceres.max_lm_diagonal), which xtfc also sets to 1e-32.
  double damping_floor = 1e-32;

  // Step 2. lambda of the paper's loss (eq. 20).
  double regularization = 0;
  // Stop the refinement (successfully) once the RMS HJB residual over the collocation points is
  // at most residual_tolerance times the RMS of r(x) there: the residual's natural scale. Ceres'
  // relative function_tolerance never fires at the rounding-noise floor, where the cost keeps
  // falling by a few per cent per iteration; 1e-12 is just above that floor. 0 disables it.
  double residual_tolerance = 1e-12;
  // Also stop (successfully) once the cost has fallen by less than stall_tolerance, relative,
  // over the last five accepted steps: at the fit's floor LM only shuffles rounding, and where
  // the features cannot fit the HJB (limits, capacity) it crawls by a fraction of a per cent a
  // step; a run that stopped only at max_num_iterations would read as not converged. (From a
  // poor start the first accepted steps can gain little before the fast ones: five, not two.)
  // It also stops at a rejected step whose predicted decrease is below the cost's own rounding
  // (internal::StallStop): no shorter step could be verified either. 0: off, both.
  double stall_tolerance = 1e-2;
  JacobianType jacobian = JacobianType::kStructured;
  // The collocation points' weights in Steps 1b and 2 (hjb_residual.h). kRelative fits the
  // residual relative to r(x); residual_tolerance compares the weighted residual with the
  // weighted r(x).
  ResidualWeighting residual_weighting = ResidualWeighting::kUniform;
  // Refine in whitened coordinates (whitening.h): the refinement's Jacobian becomes
  // near-orthonormal, so the default normal equations (and CGNR) keep full accuracy. Set false
  // to refine beta itself; then use ceres.linear_solver_type = DENSE_QR, as the raw normal
  // equations square a condition number of ~1e12 and fail.
  bool whiten = true;
  // With CGNR, the whitening's damping floor relative to unit columns (Whitening::RaiseFloor):
  // directions of the Jacobian with singular values below sqrt(whitening_floor) of its column
  // norms are damped to near zero in gamma, where CG leaves them alone. 1e-22 lets CGNR take ~3
  // CG iterations per step at 1000 and 3000 neurons (against ~20 and ~120 at the
  // policy-iteration floor, damping_floor); 0 keeps that floor. Direct linear solvers ignore it.
  double whitening_floor = 1e-22;
  // From this many neurons on, ForDimension refines by CGNR where ceres.linear_solver_type is
  // the default DENSE_NORMAL_CHOLESKY (and whiten is set): Ceres 2.1 forms J^T J single-threaded
  // in the Eigen built into Debian's libceres, so at these sizes it costs several CGNR
  // iterations, and the refinement starts at policy iteration's floor, where the whitening is
  // fresh (README, "Defaults that follow the dimension"). 0: never.
  int cgnr_from_neurons = 2000;
  ceres::Solver::Options ceres;
  // Refinement is skipped when ceres.max_num_iterations is 0.

  // The spline basis (model.basis = kSpline) refines on the given points plus
  // spline_points_per_cell in each of the grid's cells, with each residual weighted by
  // (rbar / r(x))^e relative to uniform, rbar the mean of r over the points:
  // e = spline_weight_exponent, or where that is 0 one for up to two states and two above (README,
  // "The spline basis").
  int spline_points_per_cell = 4;
  double spline_weight_exponent = 0;
  // With the spline basis, ForDimension replaces each of these settings of ceres that still holds
  // the neurons' default (SolverOptions()) by the spline's: SPARSE_NORMAL_CHOLESKY for
  // DENSE_NORMAL_CHOLESKY (its steps are sparse), DOGLEG for LEVENBERG_MARQUARDT (a rejected
  // step costs no new factorisation, and where u* switches bounds many are), an initial trust
  // region of 1e10 for 1e4 (the LQR start is far from the limited V), Ceres' own LM diagonal
  // range [1e-6, 1e32] for the constant 1e-32 (the spline's columns are not whitened), and 100
  // iterations for 30. False keeps ceres as it is (the drivers resolve their flags themselves).
  bool spline_ceres_defaults = true;

  // Where the HJB is enforced (training_region.h).
  TrainingRegionOptions region;
  // Step 3: V fitted to its own closed loop's realised costs next to the HJB (rollout_costs.h).
  RolloutOptions rollouts;

  bool IsValid(std::string* error) const;
  // These options with each size or scale left at 0 replaced by the n-state default
  // (DefaultNumHidden, DefaultNumPoints, DefaultWeightScale). Solve and SolveOnPoints call it.
  SolverOptions ForDimension(int num_states) const;
};

// How a solve ended, one value for what the summary's flags and Ceres' termination say together.
enum class SolveOutcome {
  kFailed,                     // no model: message says why
  kConverged,                  // Ceres converged: its tolerances, the residual or stall stop
  kConvergedBeforeRefinement,  // Steps 1 and 1b met the residual tolerance; Ceres not called
  kKeptLastAcceptedPoint,      // Ceres failed near its fixed point; its last accepted point kept
  kNotConverged,               // Ceres ran out of iterations or time
  kNotRefined,                 // ceres.max_num_iterations = 0: Steps 1 and 1b only, as asked
};
const char* SolveOutcomeToString(SolveOutcome outcome);

// Where a spline solve started (SolveOnPoints): its grid's beta = 0, the LQR value; the last V
// fitted onto the grid, carried beyond its own grid by its boundary cells; or that V inside its
// own grid with the LQR value beyond.
enum class SplineStart {
  kNone,  // not a spline solve
  kLqrValue,
  kLastValue,
  kLastValueInside,
};
const char* SplineStartToString(SplineStart start);

struct SolverSummary {
  bool success = false;
  SolveOutcome outcome = SolveOutcome::kFailed;
  std::string message;          // why it failed, when it did
  std::string refinement_note;  // set when Ceres could not improve on its start (see Refine)

  int num_points = 0;
  int num_hidden = 0;
  int policy_iterations = 0;  // accepted policy-iteration steps
  bool policy_iteration_rejected = false;  // a step that did not lower the cost ended Step 1b
  int iterations = 0;         // Ceres iterations of Step 2 (0 when it was skipped)
  SplineStart spline_start = SplineStart::kNone;
  bool refined = false;       // Step 2 ran (Solve skips it once the residual tolerance is met)
  bool whitened = false;      // Step 2 ran in whitened coordinates
  double whitening_floor = 0;  // the floor of that whitening (SolverOptions::whitening_floor)
  double warm_start_seconds = 0;
  double policy_iteration_seconds = 0;
  double refine_seconds = 0;
  double total_seconds = 0;
  // RMS of H beta - T after Step 1 (0 for kNone).
  double warm_start_fit_rms = 0;
  // The cost 1/2 [(1/M) sum res^2 + lambda ||beta||^2] after each step.
  double warm_start_cost = 0;
  double initial_cost = 0;  // before Step 2
  double final_cost = 0;
  // Step 2's Ceres summary; its `iterations` are the refinement's history, one entry per
  // iteration (empty when Step 2 did not run).
  ceres::Solver::Summary ceres;
  // The LQR of the problem's linearisation, solved once per run (success false where it has no
  // stabilising solution): the warm start, the origin constraint and the closed-loop runs used
  // it, and Assess() can take it.
  LqrResult lqr;

  // The training region (Solve; training_region.h): the bounding box of the collocation points,
  // the solves made, the points added around closed-loop trajectories in the last one, and the
  // final closed loop's check: runs from the domain's boundary, their states outside the
  // training box (0: it covers them) and the runs that diverged.
  Eigen::VectorXd training_lower;
  Eigen::VectorXd training_upper;
  int region_rounds = 0;
  int region_points = 0;
  int region_trajectories = 0;
  int region_states_outside = 0;
  int region_diverged = 0;
  int region_unsettled = 0;
  double region_median_gap = 0;  // |J - V| / V over those runs (training_region.h)
  double region_max_gap = 0;
  double region_seconds = 0;  // closed-loop simulation for the region (the solves not included)
  // Why the region stayed smaller than the closed loop's reach, or why a round kept was solved
  // again from the LQR value.
  std::string region_note;

  // Step 3, the rollout fit (SolverOptions::rollouts); gaps are |J - V(x0)| / J over the runs.
  int rollout_fits = 0;          // fits kept
  int rollout_points = 0;        // value data of the last fit kept
  int rollout_trajectories = 0;
  int rollout_unsettled = 0;     // of the final model's runs
  double rollout_initial_median_gap = 0;  // before the first fit
  double rollout_initial_max_gap = 0;
  double rollout_median_gap = 0;  // the final model's
  double rollout_max_gap = 0;
  double rollout_seconds = 0;    // simulation only (the fits count as refinement)
  std::string rollout_note;      // why a fit was not kept

  // A model came out (every outcome but kFailed). As with Ceres' own, a usable solution need
  // not be a converged one: check outcome, and the driver's verdicts, for that.
  bool IsSolutionUsable() const { return success && outcome != SolveOutcome::kFailed; }
  // A few lines: the steps' times and costs and Ceres' termination.
  std::string BriefReport() const;
  // BriefReport, the training region and the rollout fit, then Ceres' FullReport when Step 2 ran.
  std::string FullReport() const;
};

}  // namespace xtfc

// The machinery behind the steps below (callbacks, the least-squares kernel, the cost).
#include "xtfc/internal/solver_internal.h"
#include "xtfc/internal/spline_refinement.h"

namespace xtfc {
namespace internal {
// Ceres' verdict on a refinement into summary's outcome, iterations and cost; false (with the
// message) when it left nothing usable.
bool RecordRefinement(const ValueModel& model, SolverSummary* summary);
// The neurons' Ceres defaults with the spline's six settings (SolverOptions::
// spline_ceres_defaults).
ceres::Solver::Options SplineCeresOptions();
// SolverOptions::spline_ceres_defaults: each of ceres' settings that holds the neurons' default
// replaced by the spline's (dogleg only with a direct linear solver).
void UseSplineCeresDefaults(ceres::Solver::Options* ceres);
// Whether a spline solve on grid, with points_per_cell in each cell and other_points besides,
// fits this machine's memory; false with the reason ("spline_points_per_cell: ...") otherwise.
bool CheckSplineSize(const SplineGrid& grid, int points_per_cell, double other_points,
                     std::string* error);

}  // namespace internal
}  // namespace xtfc

namespace xtfc {

// Step 1 on given points. Sets *model's beta; model's w and b are kept. fit_rms gets the RMS
// misfit of the fit (including the tiny damping term).
//
// workspace, if given, is used for the (M + N) x N least-squares matrix and keeps its memory for
// the next step: first-touching a matrix that size costs about as much as the dense algebra of a
// Gauss-Newton step on it. lqr, if given, is the problem's (SolveLqr(problem)), which kLqr
// otherwise solves here.
template <typename Problem>
bool WarmStartFit(const Problem& problem, WarmStart warm_start, double regularization,
                  const PointMatrix& points, ValueModel* model, double* fit_rms,
                  std::string* error, Eigen::MatrixXd* workspace = nullptr,
                  const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  const int num_hidden = model->num_hidden();
  *fit_rms = 0;
  if (warm_start == WarmStart::kNone) {
    *model->mutable_beta() = Eigen::VectorXd::Zero(num_hidden);
    return true;
  }
  Eigen::MatrixXd target_matrix;
  if (warm_start == WarmStart::kQuadratic) {
    target_matrix = Linearize(problem).q;
  } else {
    LqrResult solved;
    const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
    if (!lqr.success) {
      *error = "warm_start: lqr needs the LQR solution: " + lqr.message;
      return false;
    }
    target_matrix = lqr.p;
  }
  const int num_points = static_cast<int>(points.rows());
  Eigen::MatrixXd local;
  Eigen::MatrixXd& h = workspace != nullptr ? *workspace : local;
  h.resize(num_points + num_hidden, num_hidden);  // the features, then LAPACK's workspace
  Eigen::VectorXd target(num_points);
  Eigen::VectorXd phi(num_hidden);
  for (int i = 0; i < num_points; ++i) {
    model->Features(points.row(i).data(), phi.data());
    h.row(i) = phi.transpose();
    const Eigen::Map<const Eigen::Matrix<double, n, 1>> x(points.row(i).data());
    // The features fit what the model's fixed quadratic part leaves of the target.
    target[i] = x.dot((target_matrix - model->quadratic()) * x);
  }
  Eigen::VectorXd beta;
  double misfit = 0;
  if (!internal::RegularizedLeastSquares(&h, target, 0.0, regularization, &beta, error,
                                         &misfit)) {
    return false;
  }
  *model->mutable_beta() = beta;
  *fit_rms = misfit / std::sqrt(static_cast<double>(num_points));
  return true;
}

// Step 1b: one policy-iteration step on the collocation set: with u_k = u*(Vx(beta_k)) fixed,
// minimise (1/M) sum (Vx . (A + B u_k) + r + g(u_k))^2 + lambda ||beta||^2 over beta, damped by
// floor relative to the columns (see RegularizedLeastSquares). By the envelope theorem this is
// the Gauss-Newton step of the refinement's own least-squares problem. whitening, if given,
// gets the QR's factors: the whitening at beta_k (whitening.h). workspace as for WarmStartFit.
// data, if given, adds its rows to the least-squares problem (and to the whitening): the step
// is then the Gauss-Newton step of the rollout fit's problem.
template <int n, int m>
bool PolicyIterationStep(const CollocationSet<n, m>& set, const ControlLaw<m>& law, double lambda,
                         double floor, ValueModel* model, std::string* error,
                         Whitening* whitening = nullptr, Eigen::MatrixXd* workspace = nullptr,
                         const internal::DataRows* data = nullptr) {
  Eigen::MatrixXd local;
  Eigen::MatrixXd& jacobian = workspace != nullptr ? *workspace : local;
  Eigen::VectorXd rhs;
  if (!internal::FillPolicySystem(set, law, *model, &jacobian, &rhs, error, data)) return false;
  Eigen::VectorXd beta;
  if (!internal::RegularizedLeastSquares(&jacobian, rhs, lambda, floor, &beta, error, nullptr,
                                         whitening)) {
    return false;
  }
  *model->mutable_beta() = beta;
  return true;
}

// The whitening at the model's beta (one dense QR, as a policy-iteration step without the step),
// of the HJB rows and data's rows if given.
template <int n, int m>
bool ComputeWhitening(const CollocationSet<n, m>& set, const ControlLaw<m>& law, double lambda,
                      double floor, const ValueModel& model, Whitening* whitening,
                      std::string* error, Eigen::MatrixXd* workspace = nullptr,
                      const internal::DataRows* data = nullptr) {
  Eigen::MatrixXd local;
  Eigen::MatrixXd& jacobian = workspace != nullptr ? *workspace : local;
  Eigen::VectorXd rhs;
  if (!internal::FillPolicySystem(set, law, model, &jacobian, &rhs, error, data)) return false;
  Eigen::VectorXd unused;
  return internal::RegularizedLeastSquares(&jacobian, rhs, lambda, floor, &unused, error,
                                           nullptr, whitening);
}

// Step 2 on a collocation set, from the model's current beta. With options.whiten Ceres works on
// whitened coordinates (whitening.h): from *whitening if it is given and valid, else from one QR
// at the current beta.
// data_rows (ValueDataRows, possibly none) join the HJB residuals; Ceres' block takes them over.
template <int n, int m>
bool Refine(const CollocationSet<n, m>& set, const ControlLaw<m>& law,
            const SolverOptions& options, ValueModel* model, SolverSummary* summary,
            const Whitening* whitening, internal::DataRows data_rows) {
  const int num_hidden = model->num_hidden();
  const bool whiten = options.whiten;
  std::unique_ptr<WhitenedHjb<n, m>> whitened;
  if (whiten) {
    Whitening factors;
    if (whitening != nullptr && whitening->size() == num_hidden && whitening->IsValid()) {
      factors = *whitening;
    } else if (!ComputeWhitening(set, law, options.regularization, options.damping_floor,
                                 *model, &factors, &summary->message, nullptr, &data_rows)) {
      return false;
    }
    // The floor is for CG's spectrum; direct solvers do better without it (pendulum, before
    // min_trust_region_radius was lowered: max residual 0.29 against 0.21).
    const bool iterative = options.ceres.minimizer_type == ceres::TRUST_REGION &&
                           options.ceres.linear_solver_type == ceres::CGNR;
    if (iterative && !factors.RaiseFloor(options.whitening_floor)) {
      summary->message = "whitening: LAPACK dtpqrt failed raising the floor";
      return false;
    }
    summary->whitening_floor = factors.floor;
    whitened = std::make_unique<WhitenedHjb<n, m>>(&set, model, &law, std::move(factors),
                                                   options.jacobian);
  }
  ceres::Problem::Options problem_options;
  problem_options.evaluation_callback = whitened.get();
  ceres::Problem problem(problem_options);
  double* parameters = whiten ? whitened->gamma() : model->mutable_beta()->data();
  problem.AddParameterBlock(parameters, num_hidden);
  for (int i = 0; i < set.num_points(); ++i) {
    ceres::CostFunction* cost =
        whiten ? new WhitenedHjbCostFunction<n, m>(whitened.get(), i)
               : MakeHjbCost(options.jacobian, &set, model, &law, i);
    problem.AddResidualBlock(cost, nullptr, parameters);
  }
  if (data_rows.rows() > 0) {
    Eigen::MatrixXd d = std::move(data_rows.d);
    Eigen::VectorXd target = std::move(data_rows.target);
    if (whiten) {
      // Rows j of D become j S^-1 R^-1: D beta = (D S^-1 R^-1) gamma.
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rows = d;
      whitened->whitening().WhitenRows(static_cast<int>(rows.rows()), rows.data());
      d = rows;
    }
    problem.AddResidualBlock(new internal::LinearResiduals(std::move(d), std::move(target)),
                             nullptr, parameters);
  }
  if (options.regularization > 0) {
    // lambda ||beta||^2 = ||sqrt(lambda) S^-1 R^-1 gamma||^2 in whitened coordinates.
    Eigen::MatrixXd a = Eigen::MatrixXd::Identity(num_hidden, num_hidden);
    if (whiten) {
      const Whitening& w = whitened->whitening();
      a = w.scale.cwiseInverse().asDiagonal() *
          w.r.triangularView<Eigen::Upper>().solve(Eigen::MatrixXd::Identity(num_hidden,
                                                                             num_hidden));
    }
    a *= std::sqrt(options.regularization);
    problem.AddResidualBlock(new ceres::NormalPrior(a, Eigen::VectorXd::Zero(num_hidden)),
                             nullptr, parameters);
  }
  ceres::Solver::Options ceres_options = options.ceres;
  // Whitening is the scaling; Jacobi scaling on top would spread the near-unit spectrum.
  if (whiten) ceres_options.jacobi_scaling = false;
  internal::CostThreshold threshold(internal::CostThresholdFor(set, options.residual_tolerance));
  if (options.residual_tolerance > 0) ceres_options.callbacks.push_back(&threshold);
  internal::StallStop stall(options.stall_tolerance);
  if (options.stall_tolerance > 0) ceres_options.callbacks.push_back(&stall);
  ceres::Solve(ceres_options, &problem, &summary->ceres);
  if (whiten) *model->mutable_beta() = whitened->CurrentBeta();
  summary->whitened = whiten;
  return internal::RecordRefinement(*model, summary);
}

// data, if given, adds its value residuals (rollout_costs.h) with options.rollouts.weight.
template <int n, int m>
bool Refine(const CollocationSet<n, m>& set, const ControlLaw<m>& law,
            const SolverOptions& options, ValueModel* model, SolverSummary* summary,
            const Whitening* whitening = nullptr, const RolloutCosts* data = nullptr) {
  internal::DataRows data_rows;
  if (data != nullptr && data->costs.size() > 0) {
    data_rows = internal::ValueDataRows(set, *model, *data, options.rollouts.weight);
  }
  return Refine(set, law, options, model, summary, whitening, std::move(data_rows));
}

namespace internal {

// SolveOnPoints for the spline basis (spline_refinement.h): the grid spans [lower, upper] and
// every point.
template <typename Problem>
bool SolveSplineOnPoints(const Problem& problem, const SolverOptions& options,
                         const PointMatrix& points, const Eigen::VectorXd& lower,
                         const Eigen::VectorXd& upper, ValueModel* model, SolverSummary* summary,
                         const ValueModel* initial) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  if constexpr (n > kMaxSplineStates) {
    summary->message = "basis: " + TooManySplineStates(n);
    return false;
  } else {
    const Stopwatch setup;
    Eigen::VectorXd box_lower = lower, box_upper = upper;
    for (int i = 0; i < n; ++i) {
      box_lower[i] = std::min(box_lower[i], points.col(i).minCoeff());
      box_upper[i] = std::max(box_upper[i], points.col(i).maxCoeff());
    }
    SplineGrid grid;
    if (!SplineGridFor(box_lower, box_upper, InputScale(lower, upper),
                       options.model.spline_spacing, &grid, &summary->message)) {
      return false;
    }
    if (!CheckSplineSize(grid, options.spline_points_per_cell, points.rows(),
                         &summary->message)) {
      return false;
    }
    const bool same_grid = initial != nullptr && initial->is_spline() && initial->grid() == grid;
    const SplineBlocks layout = MakeSplineBlocks(grid, kSplineRun);
    // The solve keeps the origin's coefficients on the constraint's null space; a start off it
    // (a model from elsewhere) is projected there, which keeps its V.
    const bool start_as_is = same_grid && OnOriginNullSpace(layout, initial->beta());
    if (same_grid) {
      *model = *initial;
    } else {
      *model = ValueModel(options.model, grid);
      Eigen::MatrixXd p;
      if (!OriginHessian(problem, summary->lqr, &p, &summary->message)) return false;
      model->set_quadratic(p);
    }
    summary->num_hidden = model->num_hidden();
    const Sampling sampling =
        options.sampling == Sampling::kGrid ? Sampling::kHalton : options.sampling;
    const PointMatrix cells = SplineCellPoints(model->grid(), options.spline_points_per_cell,
                                               sampling, DeriveSeed(options.sampling_seed, 300));
    PointMatrix all(points.rows() + cells.rows(), n);
    all << points, cells;
    const int count = static_cast<int>(all.rows());
    summary->num_points = count;
    // The starts to choose from (ProjectValue): on the same grid, initial's V itself; on
    // another, its V fitted with damping, and for a spline also the same fit with the LQR value
    // beyond its own grid.
    std::vector<Eigen::VectorXd> starts;
    if (initial != nullptr && !start_as_is) {
      std::vector<std::pair<bool, bool>> fits;  // (extrapolate, exact)
      if (same_grid) {
        fits = {{true, true}};
      } else if (initial->is_spline()) {
        fits = {{true, false}, {false, false}};
      } else {
        fits = {{true, false}};
      }
      for (const auto& [extrapolate, exact] : fits) {
        if (!ProjectValue(*initial, all, layout, extrapolate, exact, options.ceres.num_threads,
                          model, &summary->message)) {
          return false;
        }
        starts.push_back(model->beta());
      }
    }
    std::vector<SplinePoint<n, m>> data(count);
    double mean_r = 0;
    std::vector<int> indices;
    for (int p = 0; p < count; ++p) {
      const double* x = all.row(p).data();
      SplinePoint<n, m>& d = data[p];
      problem.Drift(x, d.drift);
      problem.InputMatrix(x, d.input);
      d.state_cost = problem.StateCost(x);
      model->QuadraticGradient(x, d.quadratic_gradient);
      indices.clear();
      grid.ForEachLocal(x, x, [&](int index, double, const double* gradient) {
        indices.push_back(index);
        d.gradients.insert(d.gradients.end(), gradient, gradient + n);
      });
      d.row.Locate(layout, indices);
      mean_r += d.state_cost / count;
    }
    const double exponent =
        options.spline_weight_exponent > 0 ? options.spline_weight_exponent : (n <= 2 ? 1 : 2);
    const double uniform = 1.0 / std::sqrt(static_cast<double>(count));
    // The floor keeps a point at the origin itself (r = 0) finite; there V is exact to second
    // order and the residual vanishes with r.
    const double floor = 1e-8 * mean_r;
    double mean_r2 = 0;
    for (SplinePoint<n, m>& d : data) {
      d.weight = uniform;
      if (mean_r > 0) d.weight *= std::pow(mean_r / std::max(d.state_cost, floor), exponent);
      mean_r2 += std::pow(d.weight / uniform * d.state_cost, 2) / count;
    }

    const ControlLaw<m> law = MakeControlLaw(problem);
    ceres::Problem ceres_problem;
    std::vector<double> places = ToPlaces(layout, model->beta());
    for (const SplinePoint<n, m>& d : data) {
      ceres::CostFunction* cost;
      if (options.jacobian == JacobianType::kAutoDiff) {
        using Functor = SplineHjbFunctor<n, m>;
        auto* autodiff =
            new ceres::DynamicAutoDiffCostFunction<Functor, kAutoDiffStride>(new Functor(&d, &law));
        for (int size : d.row.Sizes(layout)) autodiff->AddParameterBlock(size);
        autodiff->SetNumResiduals(1);
        cost = autodiff;
      } else {
        cost = new SplineHjbCostFunction<n, m>(&d, &law, &layout);
      }
      ceres_problem.AddResidualBlock(cost, nullptr, d.row.Pointers(layout, places.data()));
    }
    SetOriginManifold(layout, places.data(), &ceres_problem);
    // The fit of lower cost, the solve's own measure of which guess beyond the last grid is
    // closer; and on a new grid the LQR value (beta = 0, the first solve's start) instead where
    // it costs less than kLqrStartShare of that. A somewhat lower cost does not make a better
    // start: where the limits act, the last V's fit holds what the first solve learnt, and from
    // the LQR value the solve can end farther from the optimum (README, "The spline basis").
    auto evaluate = [&](const Eigen::VectorXd& beta, int number) {
      const std::vector<double> candidate = ToPlaces(layout, beta);
      std::copy(candidate.begin(), candidate.end(), places.begin());
      double cost = 0;
      if (!ceres_problem.Evaluate(ceres::Problem::EvaluateOptions(), &cost, nullptr, nullptr,
                                  nullptr)) {
        cost = std::numeric_limits<double>::infinity();
      }
      VLOG(1) << "spline start " << number << ": cost " << cost;
      return cost;
    };
    summary->spline_start = initial == nullptr ? SplineStart::kLqrValue : SplineStart::kLastValue;
    if (!starts.empty()) {
      double start_cost = std::numeric_limits<double>::infinity();
      for (size_t k = 0; k < starts.size(); ++k) {
        const double cost = evaluate(starts[k], static_cast<int>(k) + 1);
        if (cost < start_cost) {
          start_cost = cost;
          *model->mutable_beta() = starts[k];
          summary->spline_start = k == 0 ? SplineStart::kLastValue : SplineStart::kLastValueInside;
        }
      }
      if (!same_grid) {
        const Eigen::VectorXd lqr_value = Eigen::VectorXd::Zero(model->num_hidden());
        const double cost = evaluate(lqr_value, 0);
        if (cost < kLqrStartShare * start_cost) {
          start_cost = cost;
          *model->mutable_beta() = lqr_value;
          summary->spline_start = SplineStart::kLqrValue;
        }
      }
      if (!std::isfinite(start_cost)) {
        summary->message =
            "the initial model's V fitted onto the spline grid gives no finite HJB residual";
        return false;
      }
      const std::vector<double> chosen = ToPlaces(layout, model->beta());
      std::copy(chosen.begin(), chosen.end(), places.begin());
    }
    if (options.regularization > 0) {
      const double scale = std::sqrt(options.regularization);
      for (size_t b = 0; b < layout.start.size(); ++b) {
        double* block = places.data() + layout.start[b];
        if (ceres_problem.HasParameterBlock(block)) {
          ceres_problem.AddResidualBlock(new BlockPrior(scale, layout.size[b]), nullptr, block);
        }
      }
    }
    summary->warm_start_seconds = setup.Seconds();

    ceres::Solver::Options ceres_options = options.ceres;
    UseDissectionOrdering(grid, layout, places.data(), ceres_problem, &ceres_options);
    // rms(weighted residual) <= tol rms(weighted r), both weighted alike (for exponents above
    // one the points near the origin weigh most in both).
    CostThreshold threshold(0.5 * options.residual_tolerance * options.residual_tolerance *
                            mean_r2);
    if (options.residual_tolerance > 0) ceres_options.callbacks.push_back(&threshold);
    StallStop stall(options.stall_tolerance);
    if (options.stall_tolerance > 0) ceres_options.callbacks.push_back(&stall);
    const Stopwatch refine;
    if (ceres_options.max_num_iterations == 0) {
      summary->outcome = SolveOutcome::kNotRefined;
      double cost = 0;
      ceres_problem.Evaluate(ceres::Problem::EvaluateOptions(), &cost, nullptr, nullptr, nullptr);
      summary->warm_start_cost = summary->initial_cost = summary->final_cost = cost;
    } else {
      summary->refined = true;
      ceres::Solve(ceres_options, &ceres_problem, &summary->ceres);
      FromPlaces(layout, places, model->mutable_beta());
      summary->warm_start_cost = summary->ceres.initial_cost;
      summary->initial_cost = summary->ceres.initial_cost;
      if (!RecordRefinement(*model, summary)) return false;
    }
    summary->refine_seconds = refine.Seconds();
    return true;
  }
}

}  // namespace internal

// Algorithm 1 on given collocation points: draws the model with its inputs scaled to the box
// [lower, upper], runs Steps 1, 1b and 2. With initial (a model of the same shape, e.g. a
// previous solve's), its features and beta are the start instead of a new draw and Step 1.
// Solve() calls it once per training region; call it yourself to give your own points or to
// continue from a saved model. With data (rollout_costs.h), Step 2 also fits V to those values
// and Step 1b is skipped (it fits the HJB alone). With lqr (the problem's, SolveLqr(problem)),
// the LQR is not solved again. summary's step times and costs are this solve's; total_seconds
// accumulates. On failure returns false with summary->message set; *model is then unspecified.
// With the spline basis the grid spans [lower, upper] and the points, and initial may be any
// model: its V, fitted onto that grid unless it is already on it, is the start.
template <typename Problem>
bool SolveOnPoints(const Problem& problem, const SolverOptions& given, const PointMatrix& points,
                   const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, ValueModel* model,
                   SolverSummary* summary, const ValueModel* initial = nullptr,
                   const RolloutCosts* data = nullptr, const LqrResult* lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const SolverOptions options = given.ForDimension(n);
  const internal::Stopwatch total;
  {
    SolverSummary fresh;
    fresh.total_seconds = summary->total_seconds;
    fresh.lqr = lqr != nullptr ? *lqr : SolveLqr(problem);
    *summary = fresh;
  }
  if (!options.IsValid(&summary->message)) return false;
  if (!ValidateProblem(problem, &summary->message)) return false;
  if (points.rows() < 1 || points.cols() != n || !points.allFinite()) {
    summary->message = "collocation points must be finite rows of " + std::to_string(n) + " states";
    return false;
  }
  if (!internal::ValidateDomain(lower, upper, &summary->message)) return false;
  if (initial != nullptr && (initial->num_states() != n || initial->beta().size() < 1 ||
                             !initial->beta().allFinite())) {
    summary->message = "the initial model must have " + std::to_string(n) +
                       " states and a finite beta";
    return false;
  }
  if (options.model.basis == Basis::kSpline) {
    if (data != nullptr && data->costs.size() > 0) {
      summary->message = "rollouts: the spline basis fits the HJB alone";
      return false;
    }
    // A copy: initial may be *model, which the solve replaces before it projects initial's V.
    std::optional<ValueModel> start;
    if (initial != nullptr) start = *initial;
    if (!internal::SolveSplineOnPoints(problem, options, points, lower, upper, model, summary,
                                       start ? &*start : nullptr)) {
      return false;
    }
    summary->total_seconds += total.Seconds();
    summary->success = true;
    return true;
  }
  *model = initial != nullptr ? *initial
                              : ValueModel(options.model, internal::InputScale(lower, upper));
  if (initial == nullptr &&
      options.model.origin_constraint == OriginConstraint::kValueGradientHessian) {
    Eigen::MatrixXd p;
    if (!internal::OriginHessian(problem, summary->lqr, &p, &summary->message)) return false;
    model->set_quadratic(p);
  }
  summary->num_points = static_cast<int>(points.rows());
  summary->num_hidden = model->num_hidden();

  // One (M + N) x N buffer for every dense QR of Steps 1 and 1b (see WarmStartFit).
  Eigen::MatrixXd workspace;
  const internal::Stopwatch warm_start;
  if (initial == nullptr &&
      !WarmStartFit(problem, options.warm_start, options.warm_start_regularization, points, model,
                    &summary->warm_start_fit_rms, &summary->message, &workspace,
                    &summary->lqr)) {
    return false;
  }
  // The collocation set's per-point data belong to the refinement, but building them is part of
  // setting the problem up, so they count as warm-start time.
  const CollocationSet<n, m> set(problem, *model, points, options.residual_weighting);
  const ControlLaw<m> law = MakeControlLaw(problem);
  summary->warm_start_seconds = warm_start.Seconds();
  summary->warm_start_cost = internal::HjbCost(set, *model, law, options.regularization);

  const internal::Stopwatch policy_iteration;
  // The same relative damping floor as the LM diagonal: policy-iteration steps are undamped
  // Gauss-Newton steps for a fixed policy. With no trust region to reject a bad one, a step is
  // kept only if it lowers the cost; the first that does not ends Step 1b. With data the steps
  // carry its rows too: Gauss-Newton steps of the rollout fit's problem, by LAPACK's threaded QR
  // rather than Ceres' single-threaded normal equations.
  const bool with_data = data != nullptr && data->costs.size() > 0;
  internal::DataRows data_rows;
  if (with_data) data_rows = internal::ValueDataRows(set, *model, *data, options.rollouts.weight);
  double cost = summary->warm_start_cost + data_rows.Cost(model->beta());
  const double converged = internal::CostThresholdFor(set, options.residual_tolerance);
  // The last step's QR whitens the refinement (the Jacobian at its start point, one step
  // behind the refinement's own start; whitening needs only a nearby point).
  Whitening whitening;
  for (int k = 0; k < options.policy_iterations && (with_data || !(cost <= converged)); ++k) {
    const Eigen::VectorXd previous = model->beta();
    if (!PolicyIterationStep(set, law, options.regularization, options.damping_floor,
                             model, &summary->message, &whitening, &workspace, &data_rows)) {
      return false;
    }
    const double next = internal::HjbCost(set, *model, law, options.regularization) +
                        data_rows.Cost(model->beta());
    if (!(next < cost)) {
      *model->mutable_beta() = previous;
      summary->policy_iteration_rejected = true;
      break;
    }
    VLOG(1) << "policy iteration step " << k + 1 << ": cost " << cost << " -> " << next;
    cost = next;
    ++summary->policy_iterations;
  }
  summary->policy_iteration_seconds = policy_iteration.Seconds();
  summary->initial_cost = cost;
  summary->final_cost = cost;

  if (options.ceres.max_num_iterations > 0 && options.residual_tolerance > 0 &&
      cost <= converged && !with_data) {
    // Ceres would stop at its iteration 0; setting it up costs a Jacobian evaluation and Ceres'
    // own M x N matrix, for nothing.
    summary->refinement_note = "the residual tolerance was met before the refinement";
    summary->outcome = SolveOutcome::kConvergedBeforeRefinement;
  } else if (options.ceres.max_num_iterations == 0) {
    summary->outcome = SolveOutcome::kNotRefined;
  } else {
    const internal::Stopwatch refine;
    if (options.whiten && whitening.size() == 0 &&
        !ComputeWhitening(set, law, options.regularization, options.damping_floor,
                          *model, &whitening, &summary->message, &workspace, &data_rows)) {
      return false;
    }
    // Ceres allocates its own Jacobian; the QR buffer is no longer needed.
    workspace = Eigen::MatrixXd();
    summary->refined = true;
    if (!Refine(set, law, options, model, summary, &whitening, std::move(data_rows))) return false;
    // With data the refinement's cost has more terms than the HJB cost of Step 1b.
    if (with_data) summary->initial_cost = summary->ceres.initial_cost;
    summary->refine_seconds = refine.Seconds();
  }
  summary->total_seconds += total.Seconds();
  summary->success = true;
  return true;
}

// The checks Solve makes before any work, callable on their own (the drivers make them before
// they touch their outputs): valid options and problem, the LQR solution where the warm start or
// the origin constraint needs it, a warm-start least-squares problem that its regularisation
// makes solvable, and a running cost that is not zero at every collocation point (a domain so
// small that r underflows leaves nothing to learn). The reason starts with the option's name.
// lqr, if given, is the problem's (SolveLqr(problem)), which is otherwise solved here.
template <typename Problem>
bool CheckSolvable(const Problem& problem, const SolverOptions& given, std::string* error,
                   const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  const SolverOptions options = given.ForDimension(n);
  if (!options.IsValid(error)) return false;
  if (!ValidateProblem(problem, error)) return false;
  if (options.model.basis == Basis::kSpline) {
    if (n > kMaxSplineStates) {
      *error = "basis: " + internal::TooManySplineStates(n);
      return false;
    }
    // The grid over the domain alone; a grown training region can only add to it (a round
    // too large for the machine is not kept: Solve).
    SplineGrid grid;
    if (!internal::SplineGridFor(problem.domain.lower, problem.domain.upper,
                                 internal::InputScale(problem.domain.lower, problem.domain.upper),
                                 options.model.spline_spacing, &grid, error)) {
      return false;
    }
    const double share =
        options.region.type == TrainingRegion::kTrajectories ? options.region.point_share : 0.0;
    if (!internal::CheckSplineSize(grid, options.spline_points_per_cell,
                                   options.num_points * (1.0 + share), error)) {
      return false;
    }
  }
  const bool lqr_start = options.warm_start == WarmStart::kLqr;
  const bool hessian = options.model.origin_constraint == OriginConstraint::kValueGradientHessian;
  if (lqr_start || hessian) {
    LqrResult solved;
    const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
    Eigen::MatrixXd p;
    if (hessian && !internal::OriginHessian(problem, lqr, &p, error)) return false;
    if (!lqr.success) {
      *error = "warm_start: lqr needs the LQR solution: " + lqr.message;
      return false;
    }
  }
  if (options.warm_start != WarmStart::kNone && !(options.warm_start_regularization > 0) &&
      options.num_points < options.model.num_hidden) {
    *error = "warm_start_regularization: must be positive with fewer collocation points (" +
             std::to_string(options.num_points) + ") than neurons (" +
             std::to_string(options.model.num_hidden) + ")";
    return false;
  }
  const PointMatrix points = SamplePoints(options.sampling, problem.domain.lower,
                                          problem.domain.upper, options.num_points,
                                          options.sampling_seed);
  bool any_cost = false;
  for (int i = 0; i < points.rows() && !any_cost; ++i) {
    any_cost = problem.StateCost(points.row(i).data()) > 0;
  }
  if (!any_cost) {
    *error = "domain: the running cost r(x) is 0 at every collocation point: r is zero there, or "
             "the domain is too small for r to be represented";
    return false;
  }
  return true;
}

// How far, relative to |P| (Frobenius norm), a model's quadratic part may be from the LQR
// solution P and still count as it (CheckQuadratic). A saved model holds P to 17 significant
// digits, which read back to the same doubles; what is left to allow for is the Riccati solve
// itself, which another machine or LAPACK rounds differently.
constexpr double kQuadraticTolerance = 1e-8;

// Whether model's quadratic part is the one Solve gives a new model of problem: with
// origin_constraint value_gradient_hessian the problem's LQR solution P (to kQuadraticTolerance
// of |P|), otherwise zero. For a model from elsewhere, a file above all: the loader checks its
// shapes, not that it belongs to this problem (an edited quadratic part, or a problem renamed to
// another of the same size, gives a V whose Hessian at 0 is not the problem's). False with the
// reason, starting "quadratic: " (or the origin constraint's, where the problem has no P). lqr,
// if given, is the problem's (SolveLqr(problem)), which is otherwise solved here.
template <typename Problem>
bool CheckQuadratic(const Problem& problem, const ValueModel& model, std::string* error,
                    const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  const Eigen::MatrixXd& quadratic = model.quadratic();
  if (quadratic.rows() != n || quadratic.cols() != n) {
    *error = "quadratic: must be " + std::to_string(n) + " x " + std::to_string(n);
    return false;
  }
  const bool hessian =
      model.options().origin_constraint == OriginConstraint::kValueGradientHessian;
  Eigen::MatrixXd p = Eigen::MatrixXd::Zero(n, n);
  if (hessian) {
    LqrResult solved;
    const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
    if (!internal::OriginHessian(problem, lqr, &p, error)) return false;
    p = 0.5 * (p + p.transpose());  // as ValueModel::set_quadratic stores it
  }
  Eigen::Index row = 0, col = 0;
  const double difference = (quadratic - p).cwiseAbs().maxCoeff(&row, &col);
  const double norm = p.norm();
  if (hessian ? difference <= kQuadraticTolerance * norm : difference == 0) return true;
  std::ostringstream why;
  why << std::setprecision(3) << "quadratic: ";
  if (hessian) {
    why << "not the LQR solution P of this problem, which origin_constraint "
           "value_gradient_hessian fixes: it differs by up to "
        << difference << " (" << difference / norm << " of |P| = " << norm << "; at most "
        << kQuadraticTolerance << "): [" << row << "][" << col << "] is "
        << std::setprecision(17) << quadratic(row, col) << ", P's " << p(row, col);
  } else {
    why << "must be zero with origin_constraint "
        << OriginConstraintToString(model.options().origin_constraint)
        << " (only value_gradient_hessian sets it); [" << row << "][" << col << "] is "
        << quadratic(row, col);
  }
  *error = why.str();
  return false;
}

// The whole of Algorithm 1 over the training region (training_region.h): samples the points in
// the problem's domain and solves; with TrainingRegion::kTrajectories, then adds points around
// the states the learned closed loop visits outside the domain and solves again, up to
// options.region.rounds solves. On failure returns false with summary->message set; *model is
// then unspecified. lqr, if given, is the problem's (SolveLqr(problem)), solved here otherwise.
template <typename Problem>
bool Solve(const Problem& problem, const SolverOptions& given, ValueModel* model,
           SolverSummary* summary, const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  const SolverOptions options = given.ForDimension(n);
  *summary = SolverSummary();
  const internal::Stopwatch total;
  if (!options.IsValid(&summary->message)) return false;
  if (!ValidateProblem(problem, &summary->message)) return false;
  // Solved once (or the caller's): every solve, closed-loop run and trajectory below uses it.
  LqrResult solved;
  const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  if (!CheckSolvable(problem, options, &summary->message, &lqr)) return false;
  const Eigen::VectorXd domain_lower = problem.domain.lower;
  const Eigen::VectorXd domain_upper = problem.domain.upper;
  const PointMatrix domain_points = SamplePoints(options.sampling, domain_lower, domain_upper,
                                                 options.num_points, options.sampling_seed);
  PointMatrix points = domain_points;
  Eigen::VectorXd lower = domain_lower, upper = domain_upper;
  if (!SolveOnPoints(problem, options, points, lower, upper, model, summary, nullptr, nullptr,
                     &lqr)) {
    return false;
  }
  // The rms HJB residual on the domain's own points of the current model: the region rounds and
  // the rollout fits are judged by how it grows, and each one kept carries its own.
  const bool judged = (options.region.type == TrainingRegion::kTrajectories &&
                       options.region.rounds > 1) ||
                      options.rollouts.starts > 0;
  double domain_rms = judged ? Validate(problem, *model, domain_points).rms_residual : 0;
  // Puts back the model and summary a rejected round started from; its time stays counted.
  auto restore = [&](const ValueModel& previous, const SolverSummary& previous_summary) {
    const double seconds = summary->total_seconds;
    *model = previous;
    *summary = previous_summary;
    summary->total_seconds = seconds;
  };
  int rounds = 1, region_points = 0;
  TrajectoryTube check;
  double region_seconds = 0;
  if (options.region.type == TrainingRegion::kTrajectories) {
    const internal::Stopwatch region;
    const double first_solve = summary->total_seconds;
    const int extra = std::max(1, static_cast<int>(options.region.point_share * options.num_points));
    for (int round = 1; round < options.region.rounds; ++round) {
      const TrajectoryTube tube =
          SampleTrajectoryTube(problem, *model, domain_lower, domain_upper, options.region, extra,
                               DeriveSeed(options.sampling_seed, 100 + round), nullptr, nullptr,
                               &lqr);
      // Nothing to gain where no trajectory leaves, or where V and its closed loop already agree
      // to the closed-loop integration's accuracy.
      if (tube.states_outside == 0 || tube.max_gap <= 1e-6) break;
      PointMatrix grown(domain_points.rows() + tube.points.rows(), n);
      grown << domain_points, tube.points;
      // The features keep the domain's scale: drawn for the larger box, the same neurons spread
      // thinner over it and the domain's accuracy fell.
      const ValueModel previous = *model;
      const SolverSummary previous_summary = *summary;
      // A spline on the grown box starts from the last V (ProjectValue); the neurons keep their
      // draw, and start from the LQR warm start again.
      const ValueModel* start = previous.is_spline() ? &previous : nullptr;
      // The grown solve, judged. A spline's grown solve can end far from the optimum from the
      // last V's fit, whose guess beyond the last grid may be poor, where it would have
      // converged from the LQR value (the domain solve's own start): a rejected round that
      // started from a fit is solved again from the LQR value before the region stops growing.
      std::string why, retried;
      double grown_rms = 0;
      bool kept = false;
      for (int attempt = 0; attempt < 2 && !kept; ++attempt) {
        if (attempt == 1) {
          if (summary->spline_start != SplineStart::kLastValue &&
              summary->spline_start != SplineStart::kLastValueInside) {
            break;
          }
          VLOG(1) << "training region round " << round << ": " << why
                  << "; solving again from the LQR value";
          retried = why;
          restore(previous, previous_summary);
          start = nullptr;
        }
        if (!SolveOnPoints(problem, options, grown, domain_lower, domain_upper, model, summary,
                           start, nullptr, &lqr)) {
          // The spline's grid grows with the region and can outgrow its limits; the model of
          // the domain stands.
          if (!previous.is_spline()) return false;
          why = summary->message;
          continue;
        }
        const TrajectoryTube after =
            SampleTrajectoryTube(problem, *model, domain_lower, domain_upper, options.region, 0,
                                 options.sampling_seed, nullptr, nullptr, &lqr);
        grown_rms = Validate(problem, *model, domain_points).rms_residual;
        VLOG(1) << "training region round " << round << ": " << tube.states_outside
                << " states outside (" << tube.lqr_states_outside << " of the limited LQR's)";
        VLOG(1) << "training region round " << round << ": closed-loop |J - V| / V median "
                << tube.median_gap << " -> " << after.median_gap << ", max " << tube.max_gap
                << " -> " << after.max_gap << "; rms HJB residual on the domain " << domain_rms
                << " -> " << grown_rms;
        // Kept only if the fit on the domain itself held, and V and its own closed loop agree
        // better from the domain's boundary: fewer runs lost, or as many and a closer agreement
        // at the worst start, no worse at the median. A region larger than the model can fit
        // can improve the boundary's closed loop while V inside the domain, which is what the
        // user asked for, gets far worse. A lost run outweighs any gap: its controller fails. A
        // median below a tenth of --rollout_tolerance agrees already (the rollout fit's own
        // rule), so there its drift, at the closed-loop integration's accuracy, does not
        // outweigh the worst start.
        const int lost_before = tube.diverged + tube.unsettled;
        const int lost_after = after.diverged + after.unsettled;
        const bool median_held = after.median_gap <= tube.median_gap ||
                                 after.median_gap <= 0.1 * options.rollouts.tolerance;
        const bool closer = lost_after < lost_before ||
                            (lost_after == lost_before && median_held &&
                             after.max_gap < tube.max_gap);
        const bool held = grown_rms <= internal::kRegionResidualGrowth * domain_rms;
        kept = closer && held;
        if (!kept) {
          why = held ? "with the closed loop's states outside the domain added, V and the closed "
                       "loop's cost agreed less"
                     : "with the closed loop's states outside the domain added, the HJB residual "
                       "on the domain grew more than 10x";
        }
      }
      if (!kept) {
        restore(previous, previous_summary);
        summary->region_note =
            "not grown" + std::string(retried.empty() ? "" : " (from the LQR value too)") + ": " +
            why;
        break;
      }
      if (!retried.empty()) {
        summary->region_note = "grown from the LQR value: from the last V's fit, " + retried;
      }
      points = grown;
      domain_rms = grown_rms;
      lower = tube.lower;
      upper = tube.upper;
      region_points = static_cast<int>(tube.points.rows());
      ++rounds;
    }
    region_seconds = region.Seconds() - (summary->total_seconds - first_solve);
  }
  // Step 3. SolveOnPoints resets the summary: the region's note is kept across it.
  const std::string region_note = summary->region_note;
  RolloutCosts data;
  double rollout_seconds = 0;
  int rollout_fits = 0;
  std::string rollout_note;
  double initial_median_gap = 0, initial_max_gap = 0;
  bool rollouts = options.rollouts.starts > 0;
  if (rollouts && options.model.basis == Basis::kSpline) {
    // Its data rows would be dense in the coefficients, and the spline fits the HJB itself.
    rollouts = false;
    summary->rollout_note = "not used with the spline basis";
  }
  if (rollouts) {
    // Where the HJB already holds to the simulation's own accuracy there is nothing to fit.
    double mean_r2 = 0;
    for (int i = 0; i < domain_points.rows(); ++i) {
      const double r = problem.StateCost(domain_points.row(i).data());
      mean_r2 += r * r / domain_points.rows();
    }
    if (domain_rms <= internal::kRolloutSkip * std::sqrt(mean_r2)) {
      rollouts = false;
      summary->rollout_note = "not needed: the HJB residual is below 1e-8 of the running cost";
    }
  }
  if (rollouts) {
    const internal::Stopwatch rollout;
    const double before = summary->total_seconds;
    const uint64_t seed = DeriveSeed(options.sampling_seed, 200);
    data = SampleRolloutCosts(problem, *model, domain_lower, domain_upper, options.rollouts, seed,
                              &lqr);
    initial_median_gap = data.median_gap;
    initial_max_gap = data.max_gap;
    for (int round = 0; round < options.rollouts.rounds && data.costs.size() > 0; ++round) {
      if (data.unsettled == 0 && data.max_gap <= options.rollouts.tolerance &&
          data.median_gap <= 0.1 * options.rollouts.tolerance) {
        rollout_note = round == 0 ? "not needed: V agrees with its closed loop to the tolerance"
                                  : "stopped: V agrees with its closed loop to the tolerance";
        break;
      }
      const ValueModel previous = *model;
      const SolverSummary previous_summary = *summary;
      if (!SolveOnPoints(problem, options, points, lower, upper, model, summary, &previous,
                         &data, &lqr)) {
        return false;
      }
      RolloutCosts next =
          SampleRolloutCosts(problem, *model, domain_lower, domain_upper, options.rollouts, seed,
                             &lqr);
      const double fitted_rms = Validate(problem, *model, domain_points).rms_residual;
      VLOG(1) << "rollout fit " << round + 1 << ": |J - V| / J median " << data.median_gap
              << " -> " << next.median_gap << ", max " << data.max_gap << " -> " << next.max_gap
              << "; rms HJB residual on the domain " << domain_rms << " -> " << fitted_rms;
      // Kept only if V and the new closed loop agree better, no run is lost, and the fit on the
      // domain held (as for the training region).
      const bool residual_held = fitted_rms <= internal::kRegionResidualGrowth * domain_rms;
      if (!(next.median_gap < data.median_gap && next.max_gap <= data.max_gap &&
            next.unsettled <= data.unsettled && residual_held)) {
        restore(previous, previous_summary);
        rollout_note = residual_held
                           ? "rollout fit not kept: V and its closed loop did not agree better"
                           : "rollout fit not kept: the HJB residual on the domain grew more "
                             "than 10x";
        break;
      }
      data = std::move(next);
      domain_rms = fitted_rms;
      ++rollout_fits;
    }
    rollout_seconds = rollout.Seconds() - (summary->total_seconds - before);
  }
  if (options.region.type == TrainingRegion::kTrajectories) {
    // Where the final closed loop from the domain's boundary goes, against the training box.
    check = SampleTrajectoryTube(problem, *model, domain_lower, domain_upper, options.region, 0,
                                 options.sampling_seed, &lower, &upper, &lqr);
  }
  if (rollouts) {
    summary->rollout_fits = rollout_fits;
    summary->rollout_initial_median_gap = initial_median_gap;
    summary->rollout_initial_max_gap = initial_max_gap;
    summary->rollout_points = static_cast<int>(data.costs.size());
    summary->rollout_trajectories = data.trajectories;
    summary->rollout_unsettled = data.unsettled;
    summary->rollout_median_gap = data.median_gap;
    summary->rollout_max_gap = data.max_gap;
    summary->rollout_seconds = rollout_seconds;
    summary->rollout_note = rollout_note;
  }
  summary->region_note = region_note;
  summary->region_rounds = rounds;
  summary->region_points = region_points;
  summary->region_trajectories = check.trajectories;
  summary->region_states_outside = check.states_outside;
  summary->region_diverged = check.diverged;
  summary->region_unsettled = check.unsettled;
  summary->region_median_gap = check.median_gap;
  summary->region_max_gap = check.max_gap;
  summary->region_seconds = region_seconds;
  summary->training_lower = lower;
  summary->training_upper = upper;
  // The spline's solve adds its cells' points and counts them itself.
  if (options.model.basis != Basis::kSpline) summary->num_points = static_cast<int>(points.rows());
  summary->total_seconds = total.Seconds();
  return true;
}

}  // namespace xtfc

#endif  // XTFC_SOLVER_H_
