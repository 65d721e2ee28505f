// A six-state, two-control problem with an exact, non-quadratic value function, built backwards
// (the n-state form of tests/test_problems.h's QuarticValue), to measure xtfc above three states.
//
// Choose V*(x) = y + k y^2 / 4 with y = x^T P0 x, an input matrix B(x) and R = I. With g =
// grad V*, the drift A(x) = (S - c I) g (S skew, so g . S g = 0) and the running cost
// r(x) = c |g|^2 + |B(x)^T g|^2 / 4 >= 0 make the HJB hold exactly:
//   g . A + r - |B^T g|^2 / 4 = -c |g|^2 + r - |B^T g|^2 / 4 = 0.
// The closed loop is stabilising (dV*/dt = -c |g|^2 - |B^T g|^2 / 2 < 0), so V* is the value
// function; its Hessian at 0 is 2 P0, the Riccati solution. k = 0 makes V* quadratic.
// B(x) = B0 (1 + b x1^2): b = 0 keeps it constant. P0, S and B0 are drawn from a seed (P0 = A A^T
// / n + I / 2, S = A - A^T, B0 standard normal). Domain [-1, 1]^6, no control limit.

#ifndef XTFC_PROBLEMS_EXACT_FAMILY_H_
#define XTFC_PROBLEMS_EXACT_FAMILY_H_

#include <cstdint>
#include <random>

#include <string>
#include <utility>

#include "Eigen/Core"
#include "xtfc/control.h"
#include "xtfc/parameters.h"
#include "xtfc/problem.h"

namespace xtfc {

struct ExactFamily6 {
  static constexpr int kNumStates = 6;
  static constexpr int kNumControls = 2;
  static constexpr int n = kNumStates, m = kNumControls;

  ExactFamily6() {
    domain.lower.setConstant(-1.0);
    domain.upper.setConstant(1.0);
    Draw(family_seed);
  }

  // P0, S and B0 from seed.
  void Draw(uint64_t seed) {
    family_seed = seed;
    std::mt19937_64 engine(seed);
    std::normal_distribution<double> normal(0.0, 1.0);
    Eigen::Matrix<double, n, n> a;
    for (int i = 0; i < n * n; ++i) a.data()[i] = normal(engine);
    p0 = a * a.transpose() / n + 0.5 * Eigen::Matrix<double, n, n>::Identity();
    for (int i = 0; i < n * n; ++i) a.data()[i] = normal(engine);
    s = a - a.transpose();
    for (int i = 0; i < n * m; ++i) b0.data()[i] = normal(engine);
  }

  uint64_t family_seed = 1;   // of P0, S and B0 (Draw)
  double quartic = 1.0;       // k: 0 makes V* quadratic
  double dissipation = 0.5;   // c
  double input_variation = 0.0;  // b in B(x) = B0 (1 + b x1^2)
  Eigen::Matrix<double, n, n> p0, s;
  Eigen::Matrix<double, n, m> b0;
  Eigen::Matrix<double, m, m> control_weight = Eigen::Matrix<double, m, m>::Identity();
  Box<n> domain;
  ControlLimits<m> control_limits;

  void DeclareParameters(ParameterList* p) {
    p->Number("quartic", &quartic, "k in V* = y + k y^2 / 4, y = x^T P0 x (0: quadratic V*).",
              NonNegative());
    p->Number("input_variation", &input_variation, "b in B(x) = B0 (1 + b x1^2) (0: constant B).",
              NonNegative());
    p->Seed("family_seed", &family_seed, "Seed of P0, S and B0.", [this] { Draw(family_seed); });
  }

  template <typename T>
  void Drift(const T* x, T* a) const {
    T g[n];
    ValueGradient(x, g);
    for (int i = 0; i < n; ++i) {
      a[i] = -dissipation * g[i];
      for (int j = 0; j < n; ++j) a[i] += s(i, j) * g[j];
    }
  }
  template <typename T>
  void InputMatrix(const T* x, T* b) const {
    const T factor = 1.0 + input_variation * x[0] * x[0];
    for (int i = 0; i < n; ++i) {
      for (int k = 0; k < m; ++k) b[i * m + k] = b0(i, k) * factor;
    }
  }
  template <typename T>
  T StateCost(const T* x) const {
    T g[n], b[n * m];
    ValueGradient(x, g);
    InputMatrix(x, b);
    T r = T(0.0);
    for (int i = 0; i < n; ++i) r += dissipation * g[i] * g[i];
    for (int k = 0; k < m; ++k) {
      T p = T(0.0);
      for (int i = 0; i < n; ++i) p += b[i * m + k] * g[i];
      r += 0.25 * p * p;
    }
    return r;
  }

  bool ExactValue(const double* x, double* v) const {
    if (!Exact()) return false;
    const double y = Quadratic(x);
    *v = y + 0.25 * quartic * y * y;
    return true;
  }
  bool ExactControl(const double* x, double* u) const {
    if (!Exact()) return false;
    double g[n], b[n * m];
    ValueGradient(x, g);
    InputMatrix(x, b);
    for (int k = 0; k < m; ++k) {
      u[k] = 0;
      for (int i = 0; i < n; ++i) u[k] -= 0.5 * b[i * m + k] * g[i];
    }
    return true;
  }

 private:
  // The construction holds for R = I without limits.
  bool Exact() const {
    return control_limits.type == ControlLimitType::kNone &&
           (control_weight - Eigen::Matrix<double, m, m>::Identity()).cwiseAbs().maxCoeff() == 0;
  }
  template <typename T>
  T Quadratic(const T* x) const {
    T y = T(0.0);
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) y += x[i] * p0(i, j) * x[j];
    }
    return y;
  }
  template <typename T>
  void ValueGradient(const T* x, T* g) const {
    T px[n];
    for (int i = 0; i < n; ++i) {
      px[i] = T(0.0);
      for (int j = 0; j < n; ++j) px[i] += p0(i, j) * x[j];
    }
    T y = T(0.0);
    for (int i = 0; i < n; ++i) y += x[i] * px[i];
    for (int i = 0; i < n; ++i) g[i] = 2.0 * px[i] * (1.0 + 0.5 * quartic * y);
  }
};

}  // namespace xtfc

#endif  // XTFC_PROBLEMS_EXACT_FAMILY_H_
