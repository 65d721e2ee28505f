// Problem 4 of the paper: spacecraft detumbling.
//
//   x' = J^-1 (u - x cross (J x)),   cost int x^T Q x + u^T R u dt,
//
// x the body rates [rad/s], u the control torque [N m], J the inertia matrix [kg m^2]. Defaults
// (the paper's): J = [[20, 1.2, 0.9], [1.2, 17, 1.4], [0.9, 1.4, 15]], Q = R = I, domain
// [-1, 1]^3, no torque limit.
//
// Exact solution when Q R = k^2 I (Q = k^2 R^-1, both diagonal): V* = k x^T J x, u* = -k R^-1 x.
// With Vx = 2 k J x: B^T Vx = J^-T 2 k J x = 2 k x (J symmetric), so u* = -k R^-1 x; the
// gyroscopic term does no work, Vx . J^-1 (x cross J x) = 2 k x . (x cross J x) = 0; and the rest,
// -2 k^2 x^T R^-1 x + x^T Q x + k^2 x^T R^-1 x, vanishes exactly when Q = k^2 R^-1.

#ifndef XTFC_PROBLEMS_DETUMBLING_H_
#define XTFC_PROBLEMS_DETUMBLING_H_

#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "Eigen/LU"
#include "xtfc/control.h"
#include "xtfc/parameters.h"
#include "xtfc/problem.h"

namespace xtfc {

// Euler's equations without torque: w' = -J^-1 (w cross J w), given J and J^-1.
template <typename T>
void TorqueFreeRates(const Eigen::Matrix3d& inertia, const Eigen::Matrix3d& inertia_inverse,
                     const T* w, T* w_dot) {
  T h[3];
  for (int i = 0; i < 3; ++i) h[i] = inertia(i, 0) * w[0] + inertia(i, 1) * w[1] + inertia(i, 2) * w[2];
  const T c[3] = {w[1] * h[2] - w[2] * h[1], w[2] * h[0] - w[0] * h[2], w[0] * h[1] - w[1] * h[0]};
  for (int i = 0; i < 3; ++i) {
    w_dot[i] = -(inertia_inverse(i, 0) * c[0] + inertia_inverse(i, 1) * c[1] +
                 inertia_inverse(i, 2) * c[2]);
  }
}

// The paper's spacecraft inertia matrix [kg m^2] (also the attitude problem's default).
inline Eigen::Matrix3d PaperInertia() {
  return (Eigen::Matrix3d() << 20, 1.2, 0.9, 1.2, 17, 1.4, 0.9, 1.4, 15).finished();
}

// The parameters the detumbling and attitude problems share: J, Q's diagonal and R's.
template <typename Body>
void DeclareRigidBodyParameters(Body* body, ParameterList* p) {
  p->Numbers("inertia", &body->inertia,
             "Inertia matrix J, 9 numbers row-major [kg m^2] (default: the paper's).",
             AnyNumber(), CheckSymmetricPositiveDefinite, [body] { body->UpdateInverse(); });
  p->Numbers("q_diag", &body->state_weight, "Diagonal of Q, n comma-separated values.",
             Positive());
  // R's diagonal, an alias: the saved model records the whole R (control_weight).
  Parameter r;
  r.name = "r_diag";
  r.help = "Diagonal of R, 3 comma-separated values (default: ones; --control_weight sets a "
           "full R).";
  r.get = [] { return std::string(); };
  r.set = [body](const std::string& text, std::string* reason) {
    std::vector<double> values;
    if (!ParseNumbers(text, 3, &values, reason)) return false;
    for (double v : values) {
      *reason = Positive()(v);
      if (!reason->empty()) return false;
    }
    body->control_weight = Eigen::Vector3d(values[0], values[1], values[2]).asDiagonal();
    return true;
  };
  r.excludes = "control_weight";
  p->Add(std::move(r));
}

struct Detumbling {
  static constexpr int kNumStates = 3;
  static constexpr int kNumControls = 3;

  Detumbling() : inertia(PaperInertia()) { UpdateInverse(); }

  // Call after changing inertia.
  void UpdateInverse() { inertia_inverse = inertia.inverse(); }

  Eigen::Matrix3d inertia;
  Eigen::Matrix3d inertia_inverse;
  Eigen::Vector3d state_weight = Eigen::Vector3d::Ones();  // diag Q
  Eigen::Matrix3d control_weight = Eigen::Matrix3d::Identity();
  Box<3> domain;
  ControlLimits<3> control_limits;

  void DeclareParameters(ParameterList* p) { DeclareRigidBodyParameters(this, p); }

  // The solver settings xtfc_detumbling starts from (flag, value); the command line overrides
  // them.
  std::vector<std::pair<std::string, std::string>> DriverDefaults() const {
    double k;
    const bool closed_form = ExactGain(&k);
    return {
        // Without a closed form (Q R not a multiple of I, or a torque limit) V is not the LQR
        // value: against the verifier the spline at cells of 0.15 half widths, its region also
        // grown along the limited LQR's closed loops, was 2-8x closer to the optimum than the
        // neurons at the median, and its closed loop closer under the torque limit (README,
        // "The spline basis"). Where V is the LQR value the neurons hold it with beta = 0.
        // The neurons' settings below stand for --basis=neurons.
        {"basis", closed_form ? "neurons" : "spline"},
        {"spline_spacing", "0.15"},
        {"region_lqr_runs", closed_form ? "false" : "true"},
        // Body rates decay with time constant ~J / k ~ 20 s: 200 s brings |x| from 1.7 below
        // 1e-3.
        {"horizon", "200"},
        // Where V is not the LQR value (Q R not a multiple of I, or a torque limit) the fit is
        // capacity-bound: against the verifier, 600 neurons at scale 2 with relative residual
        // weights had 2-4x smaller V errors than 300 at 0.5, and fewer starts worse than LQR
        // (README, "Accuracy where no closed form exists"). Where V is the LQR value the
        // Hessian constraint holds it with beta = 0, at any size.
        {"num_hidden", "600"},
        {"num_points", "6000"},
        {"weight_scale", "2"},
        {"residual_weighting", "relative"},
        // From the LQR start (exact here when Q R = k^2 I) the whitened Jacobian stays close to
        // orthonormal, so CGNR needs few products and beats the normal equations at every size
        // measured (README, "Spacecraft detumbling at the paper's size").
        {"linear_solver", "cgnr"},
    };
  }

  template <typename T>
  void Drift(const T* x, T* a) const {
    TorqueFreeRates(inertia, inertia_inverse, x, a);
  }
  template <typename T>
  void InputMatrix(const T* /*x*/, T* b) const {
    for (int i = 0; i < 3; ++i) {
      for (int k = 0; k < 3; ++k) b[i * 3 + k] = T(inertia_inverse(i, k));
    }
  }
  template <typename T>
  T StateCost(const T* x) const {
    return state_weight[0] * x[0] * x[0] + state_weight[1] * x[1] * x[1] +
           state_weight[2] * x[2] * x[2];
  }

  bool ExactValue(const double* x, double* v) const {
    double k;
    if (!ExactGain(&k)) return false;
    const Eigen::Map<const Eigen::Vector3d> w(x);
    *v = k * w.dot(inertia * w);
    return true;
  }
  bool ExactControl(const double* x, double* u) const {
    double k;
    if (!ExactGain(&k)) return false;
    for (int i = 0; i < 3; ++i) u[i] = -k * x[i] / control_weight(i, i);
    return true;
  }

  // k with Q R = k^2 I, when R is diagonal, Q R a multiple of I and the torque is unlimited.
  bool ExactGain(double* k) const {
    if (control_limits.type != ControlLimitType::kNone) return false;
    const Eigen::Matrix3d off = control_weight - Eigen::Matrix3d(control_weight.diagonal().asDiagonal());
    if (off.cwiseAbs().maxCoeff() > 0) return false;
    const double k2 = state_weight[0] * control_weight(0, 0);
    for (int i = 1; i < 3; ++i) {
      if (std::abs(state_weight[i] * control_weight(i, i) - k2) > 1e-14 * k2) return false;
    }
    *k = std::sqrt(k2);
    return true;
  }
};

}  // namespace xtfc

#endif  // XTFC_PROBLEMS_DETUMBLING_H_
