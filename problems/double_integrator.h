// Problem 1 of the paper: the double integrator.
//
//   x1' = x2, x2' = u,   cost int q x^T x + rho u^2 dt,   domain [-1, 1]^2.
//
// The paper's cost is 1/2 (x^T x + u^2): q = rho = 1/2, whose solution is
// V* = (sqrt 3 / 2)(x1^2 + x2^2) + x1 x2 and u* = -x1 - sqrt 3 x2. For any q, rho > 0 the value is
// the LQR value x^T P x with the Riccati solution in closed form:
//   p12 = sqrt(q rho),  p22 = sqrt(rho (q + 2 p12)),  p11 = p12 p22 / rho,  u* = -(p12 x1 + p22 x2) / rho.

#ifndef XTFC_PROBLEMS_DOUBLE_INTEGRATOR_H_
#define XTFC_PROBLEMS_DOUBLE_INTEGRATOR_H_

#include <cmath>

#include "Eigen/Core"
#include "xtfc/control.h"
#include "xtfc/parameters.h"
#include "xtfc/problem.h"

namespace xtfc {

struct DoubleIntegrator {
  static constexpr int kNumStates = 2;
  static constexpr int kNumControls = 1;

  double state_weight = 0.5;  // q
  Eigen::Matrix<double, 1, 1> control_weight = Eigen::Matrix<double, 1, 1>::Constant(0.5);
  Box<2> domain;
  ControlLimits<1> control_limits;

  void DeclareParameters(ParameterList* p) {
    p->Number("state_weight", &state_weight, "q in r(x) = q x^T x (the paper: 1/2).", Positive());
  }

  template <typename T>
  void Drift(const T* x, T* a) const {
    a[0] = x[1];
    a[1] = T(0.0);
  }
  template <typename T>
  void InputMatrix(const T* /*x*/, T* b) const {
    b[0] = T(0.0);
    b[1] = T(1.0);
  }
  template <typename T>
  T StateCost(const T* x) const {
    return state_weight * (x[0] * x[0] + x[1] * x[1]);
  }

  // Known in closed form for every q, rho when the control is unlimited.
  bool ExactValue(const double* x, double* v) const {
    double p11, p12, p22;
    if (!Riccati(&p11, &p12, &p22)) return false;
    *v = p11 * x[0] * x[0] + 2 * p12 * x[0] * x[1] + p22 * x[1] * x[1];
    return true;
  }
  bool ExactControl(const double* x, double* u) const {
    double p11, p12, p22;
    if (!Riccati(&p11, &p12, &p22)) return false;
    u[0] = -(p12 * x[0] + p22 * x[1]) / control_weight(0, 0);
    return true;
  }

 private:
  bool Riccati(double* p11, double* p12, double* p22) const {
    if (control_limits.type != ControlLimitType::kNone) return false;
    const double rho = control_weight(0, 0);
    *p12 = std::sqrt(state_weight * rho);
    *p22 = std::sqrt(rho * (state_weight + 2 * *p12));
    *p11 = *p12 * *p22 / rho;
    return true;
  }
};

}  // namespace xtfc

#endif  // XTFC_PROBLEMS_DOUBLE_INTEGRATOR_H_
