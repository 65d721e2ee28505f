// Problem 2 of the paper: a benchmark nonlinear system with a known value function.
//
//   x1' = -x1 + x2,   x2' = -1/2 (x1 + x2 - x1^2 x2) + x1 u,   cost int x^T x + u^2 dt,
//   domain [-1, 1]^2,  V* = 1/2 x1^2 + x2^2,  u* = -x1 x2.
//
// B(0) = 0: the control has no first-order effect at the origin, so the LQR problem of the
// linearisation is the Lyapunov equation A^T P + P A + Q = 0. A(0) is Hurwitz here, so it has a
// solution, P = diag(1/2, 1), which happens to be V* itself.

#ifndef XTFC_PROBLEMS_NONLINEAR_H_
#define XTFC_PROBLEMS_NONLINEAR_H_

#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "xtfc/control.h"
#include "xtfc/problem.h"

namespace xtfc {

struct Nonlinear {
  static constexpr int kNumStates = 2;
  static constexpr int kNumControls = 1;

  Eigen::Matrix<double, 1, 1> control_weight = Eigen::Matrix<double, 1, 1>::Identity();
  Box<2> domain;
  ControlLimits<1> control_limits;

  // The solver settings xtfc_nonlinear starts from (flag, value); the command line overrides
  // them.
  std::vector<std::pair<std::string, std::string>> DriverDefaults() const {
    const bool limited = control_limits.type != ControlLimitType::kNone;
    return {
        // Under a limit V is only once differentiable where the bound switches, which the spline
        // basis resolves and smooth features do not (README, "The spline basis"); without one V*
        // is the LQR value, which either basis holds with beta = 0.
        {"basis", limited ? "spline" : "neurons"},
        // For --basis=neurons: under a limit V is not quadratic, and features twice as steep as
        // the two-state default fit it closer to the verifier's optimum (README, "Accuracy where
        // no closed form exists"). Without one V* is the LQR value, which the Hessian
        // constraint holds with beta = 0 at any scale.
        {"weight_scale", "1"},
    };
  }

  template <typename T>
  void Drift(const T* x, T* a) const {
    a[0] = -x[0] + x[1];
    a[1] = -0.5 * (x[0] + x[1] - x[0] * x[0] * x[1]);
  }
  template <typename T>
  void InputMatrix(const T* x, T* b) const {
    b[0] = T(0.0);
    b[1] = x[0];
  }
  template <typename T>
  T StateCost(const T* x) const {
    return x[0] * x[0] + x[1] * x[1];
  }

  // The closed form holds for the paper's R = 1 without limits only.
  bool ExactValue(const double* x, double* v) const {
    if (!PaperSettings()) return false;
    *v = 0.5 * x[0] * x[0] + x[1] * x[1];
    return true;
  }
  bool ExactControl(const double* x, double* u) const {
    if (!PaperSettings()) return false;
    u[0] = -x[0] * x[1];
    return true;
  }

 private:
  bool PaperSettings() const {
    return control_weight(0, 0) == 1.0 && control_limits.type == ControlLimitType::kNone;
  }
};

}  // namespace xtfc

#endif  // XTFC_PROBLEMS_NONLINEAR_H_
