#include "xtfc/solver.h"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <iomanip>
#include <sstream>
#include <vector>

#include "src/lapack.h"

namespace xtfc {

SolverOptions::SolverOptions() {
  // Why each differs from Ceres' own; the measurements behind them are in the README ("Where
  // the time goes", "Why Gauss-Newton reaches 1e-12 here").
  ceres.minimizer_type = ceres::TRUST_REGION;
  ceres.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  // With the refinement whitened (SolverOptions::whiten) the normal equations keep their
  // accuracy (they square the whitened Jacobian's condition, near 1, not the raw ~1e12), and
  // forming them costs half a QR's flops. CGNR is faster still at large sizes, but far from a
  // good start the whitening goes stale and every step runs CG to its cap, so it is not the
  // default.
  ceres.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  // For CGNR: Jacobi preconditioning would, with beta one parameter block, form the whole N x N
  // J^T J in Ceres' scalar loops; whitening already is the preconditioner.
  ceres.preconditioner_type = ceres::IDENTITY;
  // Near-exact Gauss-Newton steps from CGNR. With the whitening floor CG converges in a few
  // products or runs to the cap below, whatever eta, so the tight value costs nothing.
  ceres.eta = 1e-10;
  // With the whitening floor (SolverOptions::whitening_floor) a CGNR step converges in a few CG
  // iterations while the residual has parts in the resolved directions; once it sits in the
  // floor-damped band, CG creeps. A capped step still gets most of that step's decrease, and the
  // next LM iteration, with a fresh Jacobian, makes better use of the time than the rest of the
  // CG run would; at this cap an LM iteration stays within a few Gauss-Newton steps' algebra.
  ceres.max_linear_solver_iterations = 15;
  // The cost keeps falling slowly for ever on these ill-conditioned problems, past the point
  // where the validation error moves.
  ceres.max_num_iterations = 30;
  // Ceres' defaults stop at the accuracy of a photo-reconstruction; an HJB residual near double
  // precision needs all three tight. function_tolerance is relative.
  ceres.function_tolerance = 1e-15;
  ceres.gradient_tolerance = 1e-20;
  ceres.parameter_tolerance = 1e-14;
  // Ceres' own 1e4. From the LQR warm start the Gauss-Newton step is nearly exact; a small
  // radius damps the first steps so much that the iterations end far less accurate.
  ceres.initial_trust_region_radius = 1e4;
  // The random-feature Jacobian is numerically rank deficient (condition ~1e12 after Jacobi
  // scaling) and V* sits in its small singular directions: any damping above ~1e-20 of the
  // unit diagonal caps max |V - V*| near 1e-8 (Ceres' 1e-6 floor does, and so does dogleg's
  // fixed mu = 1e-8 times it). Clamping the diagonal to 1e-32 makes LM and dogleg take
  // Gauss-Newton steps, safeguarded still by the trust region's accept/reject test: each
  // rejection divides the radius by 2, 4, 8, ..., so the damping 1e-32 / radius reaches the
  // Jacobian's unit scale after ~15 rejections and overwhelms it after ~18.
  ceres.min_lm_diagonal = 1e-32;
  ceres.max_lm_diagonal = 1e-32;
  // Ceres' own 1e-32 ends the solve at that 15th rejection, just before the damping can act, so
  // from a poor start LM never moves; 1e-50 leaves it room.
  ceres.min_trust_region_radius = 1e-50;
  ceres.logging_type = ceres::SILENT;
  ceres.num_threads = 1;
}

namespace {

bool CheckTolerance(const char* name, double value, std::string* error) {
  if (std::isnan(value) || value < 0) {
    std::ostringstream out;
    out << name << " must be a non-negative number, got " << value;
    *error = out.str();
    return false;
  }
  return true;
}

}  // namespace

int DefaultNumPoints(int num_states) {
  return num_states <= 2 ? 400 : 10 * DefaultNumHidden(num_states);
}

SolverOptions SolverOptions::ForDimension(int num_states) const {
  SolverOptions options = *this;
  options.model = model.ForDimension(num_states);
  if (options.num_points == 0) options.num_points = DefaultNumPoints(num_states);
  if (options.model.basis == Basis::kSpline) {
    if (options.spline_ceres_defaults) internal::UseSplineCeresDefaults(&options.ceres);
    return options;
  }
  if (options.cgnr_from_neurons > 0 && options.model.num_hidden >= options.cgnr_from_neurons &&
      options.whiten && options.ceres.linear_solver_type == ceres::DENSE_NORMAL_CHOLESKY) {
    options.ceres.linear_solver_type = ceres::CGNR;
  }
  return options;
}

bool SolverOptions::IsValid(std::string* error) const {
  if (!model.IsValid(error)) return false;
  if (!region.IsValid(error)) return false;
  if (!rollouts.IsValid(error)) return false;
  if (spline_points_per_cell < 1) {
    *error = "spline_points_per_cell must be positive, got " +
             std::to_string(spline_points_per_cell);
    return false;
  }
  if (!(std::isfinite(spline_weight_exponent) && spline_weight_exponent >= 0)) {
    *error = "spline_weight_exponent must be non-negative and finite (0: from the dimension)";
    return false;
  }
  if (cgnr_from_neurons < 0) {
    *error = "cgnr_from_neurons must be >= 0 (0: never), got " + std::to_string(cgnr_from_neurons);
    return false;
  }
  if (num_points < 0) {
    *error = "num_points must be positive (or 0: from the dimension), got " +
             std::to_string(num_points);
    return false;
  }
  if (policy_iterations < 0) {
    *error = "policy_iterations must be non-negative, got " + std::to_string(policy_iterations);
    return false;
  }
  if (!CheckTolerance("regularization", regularization, error) ||
      !CheckTolerance("warm_start_regularization", warm_start_regularization, error) ||
      !CheckTolerance("residual_tolerance", residual_tolerance, error) ||
      !CheckTolerance("function_tolerance", ceres.function_tolerance, error) ||
      !CheckTolerance("gradient_tolerance", ceres.gradient_tolerance, error) ||
      !CheckTolerance("parameter_tolerance", ceres.parameter_tolerance, error)) {
    return false;
  }
  if (!CheckTolerance("damping_floor", damping_floor, error)) return false;
  if (!(damping_floor < 1)) {
    std::ostringstream out;
    out << "damping_floor must be below 1 (relative to unit columns), got " << damping_floor;
    *error = out.str();
    return false;
  }
  if (!CheckTolerance("whitening_floor", whitening_floor, error)) return false;
  if (!CheckTolerance("stall_tolerance", stall_tolerance, error)) return false;
  if (!(stall_tolerance < 1)) {
    *error = "stall_tolerance must be below 1, got " + std::to_string(stall_tolerance);
    return false;
  }
  if (!std::isfinite(whitening_floor) || whitening_floor >= 1) {
    std::ostringstream out;
    out << "whitening_floor must be below 1 (relative to unit columns), got " << whitening_floor;
    *error = out.str();
    return false;
  }
  if (!std::isfinite(regularization) || !std::isfinite(warm_start_regularization)) {
    *error = "regularization must be finite";
    return false;
  }
  if (!(ceres.initial_trust_region_radius > 0) ||
      !std::isfinite(ceres.initial_trust_region_radius)) {
    std::ostringstream out;
    out << "initial_trust_region_radius must be positive and finite, got "
        << ceres.initial_trust_region_radius;
    *error = out.str();
    return false;
  }
  // Ceres 2.1 aborts inside CGNR on a preconditioner it only implements for ITERATIVE_SCHUR,
  // and SUBSET needs residual blocks that only Solve creates.
  if (ceres.linear_solver_type == ceres::CGNR && ceres.preconditioner_type != ceres::IDENTITY &&
      ceres.preconditioner_type != ceres::JACOBI) {
    std::string name = ceres::PreconditionerTypeToString(ceres.preconditioner_type);
    std::transform(name.begin(), name.end(), name.begin(),
                   [](unsigned char c) { return std::tolower(c); });
    *error = "preconditioner: cgnr takes identity or jacobi, got " + name;
    return false;
  }
  std::string ceres_error;
  if (!ceres.IsValid(&ceres_error)) {
    *error = "ceres: " + ceres_error;
    return false;
  }
  return true;
}

std::string SolverSummary::BriefReport() const {
  std::ostringstream out;
  out << "xtfc: " << num_hidden << " neurons, " << num_points << " points\n"
      << "  warm start   " << warm_start_seconds << " s, fit rms " << warm_start_fit_rms
      << ", cost " << warm_start_cost << "\n";
  if (policy_iterations > 0 || policy_iteration_rejected) {
    // The time includes a rejected step's: it was paid for.
    out << "  policy iter  " << policy_iterations << " steps"
        << (policy_iteration_rejected ? " (and 1 rejected)" : "") << ", "
        << policy_iteration_seconds << " s, cost " << initial_cost << "\n";
  }
  out << "  refinement   " << refine_seconds << " s, " << iterations << " iterations, cost "
      << initial_cost << " -> " << final_cost << "\n";
  if (!ceres.message.empty()) out << "  ceres        " << ceres.message << "\n";
  if (!refinement_note.empty()) out << "  note         " << refinement_note << "\n";
  out << "  outcome      " << SolveOutcomeToString(outcome) << "\n";
  out << "  total        " << total_seconds << " s";
  if (!success) out << "\n  FAILED: " << message;
  return out.str();
}

std::string SolverSummary::FullReport() const {
  std::ostringstream out;
  out << BriefReport() << "\n";
  if (region_rounds > 0) {
    out << "  region       " << region_rounds << " solve(s), " << region_points
        << " trajectory points; closed loop from the boundary: " << region_trajectories
        << " runs, " << region_diverged << " diverged, " << region_unsettled << " unsettled, "
        << region_states_outside << " states outside the training box, median |J - V| / V "
        << region_median_gap << "\n";
    if (!region_note.empty()) out << "  note         " << region_note << "\n";
  }
  if (rollout_trajectories > 0) {
    out << "  rollout fit  " << rollout_fits << " fit(s) kept, " << rollout_points
        << " values from " << rollout_trajectories << " runs, |J - V(x0)| / J median "
        << rollout_initial_median_gap << " -> " << rollout_median_gap << ", max "
        << rollout_initial_max_gap << " -> " << rollout_max_gap << "\n";
  }
  if (!rollout_note.empty()) out << "  note         " << rollout_note << "\n";
  if (refined) out << ceres.FullReport() << "\n";
  return out.str();
}

namespace internal {

bool RegularizedLeastSquares(Eigen::MatrixXd* stacked, const Eigen::VectorXd& b, double mu,
                             double floor, Eigen::VectorXd* x, std::string* error,
                             double* residual_norm, Whitening* factor) {
  const int cols = static_cast<int>(stacked->cols());
  const int rows = static_cast<int>(stacked->rows()) - cols;
  CHECK_EQ(b.size(), rows);
  auto a = stacked->topRows(rows);
  // Solve for y = S x with unit-norm columns, so that floor means the same for every problem.
  Eigen::VectorXd scale = a.colwise().norm().transpose();
  for (int j = 0; j < cols; ++j) {
    if (!(scale[j] > 0)) scale[j] = 1.0;
  }
  a *= scale.cwiseInverse().asDiagonal();
  // The damping rows under A: one QR solves the Tikhonov problem without forming the normal
  // equations, whose condition number is the square of A's.
  stacked->bottomRows(cols).setZero();
  for (int j = 0; j < cols; ++j) {
    (*stacked)(rows + j, j) = std::sqrt(mu / (scale[j] * scale[j]) + floor);
  }
  if (rows < cols && !(mu > 0 || floor > 0)) {
    *error = "least squares with fewer equations (" + std::to_string(rows) +
             ") than unknowns (" + std::to_string(cols) + ") needs a positive regularization";
    return false;
  }
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(rows + cols);
  rhs.head(rows) = b;
  const int total = rows + cols;
  const int one = 1;
  int info = 0;
  int lwork = -1;
  double query = 0;
  dgels_("N", &total, &cols, &one, stacked->data(), &total, rhs.data(), &total, &query, &lwork,
         &info);
  lwork = static_cast<int>(query);
  std::vector<double> work(std::max(1, lwork));
  dgels_("N", &total, &cols, &one, stacked->data(), &total, rhs.data(), &total, work.data(),
         &lwork, &info);
  if (info != 0) {
    *error = info > 0 ? "least squares matrix is rank deficient; raise the regularization"
                      : "LAPACK dgels failed (info " + std::to_string(info) + ")";
    return false;
  }
  *x = rhs.head(cols).cwiseQuotient(scale);
  if (residual_norm != nullptr) *residual_norm = rhs.tail(rows).norm();
  if (factor != nullptr) {
    // dgels leaves R in the upper triangle of the first cols rows.
    factor->r = stacked->topRows(cols).triangularView<Eigen::Upper>();
    factor->scale = scale;
    factor->floor = floor;
  }
  if (!x->allFinite()) {
    *error = "least squares solution is not finite; raise the regularization";
    return false;
  }
  return true;
}

ceres::Solver::Options SplineCeresOptions() {
  ceres::Solver::Options ceres = SolverOptions().ceres;
  ceres.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  ceres.trust_region_strategy_type = ceres::DOGLEG;
  ceres.initial_trust_region_radius = 1e10;
  ceres.min_lm_diagonal = 1e-6;
  ceres.max_lm_diagonal = 1e32;
  ceres.max_num_iterations = 100;
  return ceres;
}

void UseSplineCeresDefaults(ceres::Solver::Options* ceres) {
  const ceres::Solver::Options neurons = SolverOptions().ceres;
  const ceres::Solver::Options spline = SplineCeresOptions();
  if (ceres->linear_solver_type == neurons.linear_solver_type) {
    ceres->linear_solver_type = spline.linear_solver_type;
  }
  if (ceres->trust_region_strategy_type == neurons.trust_region_strategy_type &&
      !IsIterative(ceres->linear_solver_type)) {
    ceres->trust_region_strategy_type = spline.trust_region_strategy_type;
  }
  if (ceres->initial_trust_region_radius == neurons.initial_trust_region_radius) {
    ceres->initial_trust_region_radius = spline.initial_trust_region_radius;
  }
  if (ceres->min_lm_diagonal == neurons.min_lm_diagonal) {
    ceres->min_lm_diagonal = spline.min_lm_diagonal;
  }
  if (ceres->max_lm_diagonal == neurons.max_lm_diagonal) {
    ceres->max_lm_diagonal = spline.max_lm_diagonal;
  }
  if (ceres->max_num_iterations == neurons.max_num_iterations) {
    ceres->max_num_iterations = spline.max_num_iterations;
  }
}

bool CheckSplineSize(const SplineGrid& grid, int points_per_cell, double other_points,
                     std::string* error) {
  const int n = grid.num_states();
  double cells = 1;
  for (int i = 0; i < n; ++i) cells *= grid.cells()[i];
  const double points = cells * points_per_cell + other_points;
  // A point's residual is over at most two runs (kSplineRun) per line of its cell's 4^n
  // coefficients, and the origin's block. Ceres' sparse normal equations hold a product term for
  // each pair of a residual's blocks while they build J^T J's structure; the points' own data
  // hold each coefficient's gradient and place; J^T J and its Cholesky factor have about 7^n
  // entries per coefficient, with room for fill.
  const double entries = std::pow(4.0, n);
  const double blocks = 2.0 * std::pow(4.0, n - 1) + 1;
  const double bytes = points * (8.0 * blocks * (blocks + 1) + entries * (8.0 * n + 48.0)) +
                       grid.num_coefficients() * (32.0 * std::pow(7.0, n) + 200.0);
  const double memory = static_cast<double>(sysconf(_SC_PHYS_PAGES)) * sysconf(_SC_PAGE_SIZE);
  std::ostringstream out;
  out << std::setprecision(3);
  if (!(points <= 1e9)) {
    out << "spline_points_per_cell: " << points << " collocation points over " << cells
        << " cells (at most 1e9)";
  } else if (memory > 0 && bytes > 0.8 * memory) {
    out << "spline_points_per_cell: " << points << " collocation points over " << cells
        << " cells need about " << bytes / 1e9 << " GB, more than this machine's "
        << memory / 1e9 << " GB; raise --spline_spacing or lower the points per cell";
  } else {
    return true;
  }
  *error = out.str();
  return false;
}

bool RecordRefinement(const ValueModel& model, SolverSummary* summary) {
  if (!summary->ceres.IsSolutionUsable()) {
    // Near the Gauss-Newton fixed point (policy iteration often leaves it there) the LM steps
    // can all come out "invalid" (a model cost change of zero up to rounding), and Ceres then
    // reports FAILURE although the parameters hold its last accepted, best point. Keep that
    // point when it is finite and no worse than the start, and say so; otherwise fail.
    const double final_cost = summary->ceres.final_cost;
    if (!model.beta().allFinite() || !std::isfinite(final_cost) ||
        !(final_cost <= summary->ceres.initial_cost)) {
      summary->message = "ceres: " + summary->ceres.message;
      return false;
    }
    summary->refinement_note = "ceres stopped early (" + summary->ceres.message +
                               "); kept its last accepted point";
    summary->outcome = SolveOutcome::kKeptLastAcceptedPoint;
  } else {
    summary->outcome = summary->ceres.termination_type == ceres::NO_CONVERGENCE
                           ? SolveOutcome::kNotConverged
                           : SolveOutcome::kConverged;
  }
  summary->final_cost = summary->ceres.final_cost;
  summary->iterations = std::max(0, static_cast<int>(summary->ceres.iterations.size()) - 1);
  return true;
}

Eigen::VectorXd InputScale(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper) {
  return lower.cwiseAbs().cwiseMax(upper.cwiseAbs());
}

}  // namespace internal
}  // namespace xtfc
