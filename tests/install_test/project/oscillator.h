// A user's own problem: a damped nonlinear oscillator whose input gain grows with the
// displacement,
//   x1' = -x1 + x2,   x2' = -x1 - x2 + (1 + x1^2) u,
// with the running cost r(x) = 2 (x1^2 + x2^2) + x2^2 (1 + x1^2)^2 and u^2: built backwards
// from V*(x) = x1^2 + x2^2 (then u* = -x2 (1 + x1^2)), so the answer is known exactly.
#ifndef OSCILLATOR_H_
#define OSCILLATOR_H_

#include "xtfc/xtfc.h"

struct Oscillator {
  static constexpr const char* kName = "oscillator";  // in saved models (xtfc::cli::Main)
  static constexpr int kNumStates = 2;
  static constexpr int kNumControls = 1;

  Eigen::Matrix<double, 1, 1> control_weight = Eigen::Matrix<double, 1, 1>::Identity();
  xtfc::Box<2> domain;  // [-1, 1]^2

  template <typename T>
  void Drift(const T* x, T* a) const {
    a[0] = -x[0] + x[1];
    a[1] = -x[0] - x[1];
  }
  template <typename T>
  void InputMatrix(const T* x, T* b) const {  // n x m, row-major
    b[0] = T(0.0);
    b[1] = 1.0 + x[0] * x[0];
  }
  template <typename T>
  T StateCost(const T* x) const {
    const T g = 1.0 + x[0] * x[0];
    return 2.0 * (x[0] * x[0] + x[1] * x[1]) + x[1] * x[1] * g * g;
  }
  bool ExactValue(const double* x, double* v) const {
    *v = x[0] * x[0] + x[1] * x[1];
    return true;
  }
  bool ExactControl(const double* x, double* u) const {
    u[0] = -x[1] * (1.0 + x[0] * x[0]);
    return true;
  }
};

#endif  // OSCILLATOR_H_
