// Accuracy and stability of a learned value function.
//
// Validate() evaluates, on points never used for training (sampling.h's ValidationPoints), the
// HJB residual of the learned V and, where the problem knows its exact solution, |V - V*| and
// |u - u*|. CheckStability() linearises the learned closed loop x' = A(x) + B(x) u(x) at the
// origin with Jets and compares 1/2 d^2V/dx^2(0) with the LQR Riccati solution P: the stationary
// HJB has several solutions (every Riccati solution gives one for a linear problem) and only the
// stabilising one is the value function, whose Hessian at 0 is 2 P.
//
//   xtfc::ValidationReport report = xtfc::Validate(problem, model, points);
//   xtfc::StabilityReport stability = xtfc::CheckStability(problem, model);
//   if (!stability.stabilising) ...

#ifndef XTFC_VALIDATION_H_
#define XTFC_VALIDATION_H_

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "Eigen/Core"
#include "ceres/jet.h"
#include "xtfc/hjb_residual.h"
#include "xtfc/lqr.h"
#include "xtfc/policy.h"
#include "xtfc/problem.h"
#include "xtfc/sampling.h"
#include "xtfc/value_model.h"

namespace xtfc {

struct ValidationReport {
  int points = 0;
  double max_abs_residual = 0;
  double rms_residual = 0;
  double max_abs_value = 0;  // max |V| over the points
  // A first-order bound of V's own rounding error, eps * ValueModel::RoundingScale(x), at its
  // largest over the points. Where a fit's weights cancel (|beta| ~ 1e13 against V ~ 1) it is
  // far above the fit's error and V is noise at that level, in any evaluation order.
  double max_value_rounding = 0;
  // Only where the problem knows V* (and u*) for its parameters.
  bool has_exact_value = false;
  double max_abs_value_error = 0;
  double rms_value_error = 0;
  double max_abs_exact_value = 0;  // max |V*| over the points, to state relative errors
  bool has_exact_control = false;
  double max_abs_control_error = 0;
};

// Columns of Validate()'s per-point output.
enum ValidationColumn { kValueColumn, kExactValueColumn, kValueErrorColumn, kResidualColumn };

// per_point, if given, gets one row per point: V, V* (NaN if unknown), |V - V*|, residual.
template <typename Problem>
ValidationReport Validate(const Problem& problem, const ValueModel& model,
                          const PointMatrix& points, Eigen::MatrixXd* per_point = nullptr) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const Policy<Problem> policy(problem, model);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  ValidationReport report;
  report.points = static_cast<int>(points.rows());
  if (per_point != nullptr) per_point->resize(points.rows(), 4);
  bool all_value = true;
  bool all_control = true;
  double sum_res2 = 0;
  double sum_err2 = 0;
  for (int p = 0; p < report.points; ++p) {
    const double* x = points.row(p).data();
    double vx[n];
    double u[m];
    double a[n];
    double b[n * m];
    model.Gradient(x, vx);
    problem.Drift(x, a);
    problem.InputMatrix(x, b);
    const double res =
        HjbResidual<double, n, m>(policy.law(), a, b, problem.StateCost(x), vx, u);
    report.max_abs_residual = std::max(report.max_abs_residual, std::abs(res));
    sum_res2 += res * res;
    const double v = model.Value(x);
    report.max_abs_value = std::max(report.max_abs_value, std::abs(v));
    report.max_value_rounding =
        std::max(report.max_value_rounding,
                 std::numeric_limits<double>::epsilon() * model.RoundingScale(x));
    double v_exact = nan;
    if (all_value && ExactValue(problem, x, &v_exact)) {
      const double err = std::abs(v - v_exact);
      report.max_abs_value_error = std::max(report.max_abs_value_error, err);
      report.max_abs_exact_value = std::max(report.max_abs_exact_value, std::abs(v_exact));
      sum_err2 += err * err;
    } else {
      all_value = false;
      v_exact = nan;
    }
    double u_exact[m];
    if (all_control && ExactControl(problem, x, u_exact)) {
      for (int k = 0; k < m; ++k) {
        report.max_abs_control_error =
            std::max(report.max_abs_control_error, std::abs(u[k] - u_exact[k]));
      }
    } else {
      all_control = false;
    }
    if (per_point != nullptr) {
      (*per_point)(p, kValueColumn) = v;
      (*per_point)(p, kExactValueColumn) = v_exact;
      (*per_point)(p, kValueErrorColumn) = std::abs(v - v_exact);
      (*per_point)(p, kResidualColumn) = res;
    }
  }
  if (report.points > 0) {
    report.rms_residual = std::sqrt(sum_res2 / report.points);
    report.rms_value_error = std::sqrt(sum_err2 / report.points);
  }
  report.has_exact_value = all_value && report.points > 0;
  report.has_exact_control = all_control && report.points > 0;
  if (!report.has_exact_value) {
    report.max_abs_value_error = report.rms_value_error = report.max_abs_exact_value = 0;
  }
  if (!report.has_exact_control) report.max_abs_control_error = 0;
  return report;
}

struct StabilityReport {
  // |A(0) + B(0) u(0)|: 0 when the origin is an equilibrium of the learned closed loop (always
  // under OriginConstraint::kValueAndGradient).
  double closed_loop_drift_at_origin = 0;
  // Eigenvalues of the closed loop's Jacobian at 0 and the largest real part.
  Eigen::VectorXcd eigenvalues;
  double max_real_part = 0;
  // ||1/2 d^2V/dx^2(0) - P|| / ||P|| (Frobenius) where the LQR problem is solvable, else NaN.
  bool lqr_available = false;
  double hessian_mismatch = std::numeric_limits<double>::quiet_NaN();
  // max_real_part < 0 and, where LQR is available, hessian_mismatch <= kMaxHessianMismatch.
  bool stabilising = false;
  std::string message;  // one line saying why not, when not
};

// A non-stabilising HJB solution has a Hessian at 0 built from another Riccati solution, an
// O(1) relative difference; a stabilising one learned to the accuracy xtfc reaches differs by
// < 1e-4. 0.1 separates the two with room to spare for coarse models.
constexpr double kMaxHessianMismatch = 0.1;

// lqr, if given, is the problem's (SolveLqr(problem)), which is otherwise solved here.
template <typename Problem>
StabilityReport CheckStability(const Problem& problem, const ValueModel& model,
                               const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  using Jet = ceres::Jet<double, n>;
  const Policy<Problem> policy(problem, model);
  StabilityReport report;

  Jet x[n];
  for (int i = 0; i < n; ++i) x[i] = Jet(0.0, i);
  Jet xdot[n];
  policy.ClosedLoop(x, xdot);
  Eigen::MatrixXd jacobian(n, n);
  double drift2 = 0;
  for (int i = 0; i < n; ++i) {
    jacobian.row(i) = xdot[i].v.transpose();
    drift2 += xdot[i].a * xdot[i].a;
  }
  report.closed_loop_drift_at_origin = std::sqrt(drift2);
  report.eigenvalues = Eigenvalues(jacobian);
  report.max_real_part = report.eigenvalues.real().maxCoeff();

  Jet vx[n];
  model.Gradient(x, vx);
  Eigen::MatrixXd half_hessian(n, n);
  for (int i = 0; i < n; ++i) half_hessian.row(i) = 0.5 * vx[i].v.transpose();

  LqrResult solved;
  const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  report.lqr_available = lqr.success;
  if (lqr.success) {
    report.hessian_mismatch = (half_hessian - lqr.p).norm() / lqr.p.norm();
  }

  report.stabilising = report.max_real_part < 0;
  if (!report.stabilising) {
    report.message = "the learned closed loop is not asymptotically stable at the origin (max Re "
                     "eig = " + std::to_string(report.max_real_part) + ")";
  } else if (lqr.success && !(report.hessian_mismatch <= kMaxHessianMismatch)) {
    report.stabilising = false;
    report.message = "1/2 d2V/dx2(0) differs from the LQR Riccati solution by " +
                     std::to_string(report.hessian_mismatch) +
                     " (relative): V solves the HJB on a non-stabilising branch";
  }
  return report;
}

// The largest sublevel set {V <= c} inside the training box: c is the least V on the box's
// boundary, so the connected part of {V <= c} around the origin lies in the box. Where the
// learned V decreases along the learned closed loop (dV/dt = Vx . f(x, u(x)) < 0), starts inside
// stay inside, so their trajectories never leave the region where the HJB was enforced.
struct SublevelReport {
  double level = 0;            // c
  int domain_points = 0;       // domain sample points checked
  double domain_fraction = 0;  // share of them with V <= c
  // Of those with V <= c (and x != 0): where V does not decrease along the closed loop.
  int not_decreasing = 0;
};

// boundary_samples points on the box's boundary (its corners first) give c; domain_points are
// the states the domain is judged by (e.g. ValidationPoints).
template <typename Problem>
SublevelReport SublevelSet(const Problem& problem, const ValueModel& model,
                           const Eigen::VectorXd& box_lower, const Eigen::VectorXd& box_upper,
                           const PointMatrix& domain_points, int boundary_samples = 20000,
                           uint64_t seed = 1) {
  constexpr int n = Problem::kNumStates;
  const Policy<Problem> policy(problem, model);
  SublevelReport report;
  report.level = std::numeric_limits<double>::infinity();
  const PointMatrix boundary = BoundaryPoints(box_lower, box_upper, boundary_samples, seed);
  for (int i = 0; i < boundary.rows(); ++i) {
    report.level = std::min(report.level, model.Value(boundary.row(i).data()));
  }
  report.domain_points = static_cast<int>(domain_points.rows());
  int inside = 0;
  for (int i = 0; i < domain_points.rows(); ++i) {
    const double* x = domain_points.row(i).data();
    if (!(model.Value(x) <= report.level)) continue;
    ++inside;
    double vx[n], xdot[n];
    policy.Gradient(x, vx);
    policy.ClosedLoop(x, xdot);
    double rate = 0, norm = 0;
    for (int k = 0; k < n; ++k) {
      rate += vx[k] * xdot[k];
      norm += x[k] * x[k];
    }
    report.not_decreasing += norm > 0 && !(rate < 0);
  }
  if (report.domain_points > 0) {
    report.domain_fraction = static_cast<double>(inside) / report.domain_points;
  }
  return report;
}

}  // namespace xtfc

#endif  // XTFC_VALIDATION_H_
