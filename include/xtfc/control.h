// The control law u*(x) as a function of the value gradient, and the control cost g(u).
//
// For control-affine dynamics x' = A(x) + B(x) u and running cost r(x) + g(u) the HJB
// minimisation over u (paper, eq. 11) is min_u (B^T Vx) . u + g(u). With p = B(x)^T Vx:
//
//   ControlLimitType::kNone  g(u) = u^T R u             u* = -1/2 R^-1 p          (eq. 14)
//   ControlLimitType::kClip  g(u) = u^T R u, lo <= u <= hi, R diagonal:
//                            u*_i = clamp(-p_i / (2 R_ii), lo_i, hi_i)
//   ControlLimitType::kTanh  g(u) = 2 sum_i R_ii int_0^{u_i} ubar_i atanh(v / ubar_i) dv,
//                            symmetric bounds ubar = hi = -lo, R diagonal:
//                            u*_i = -ubar_i tanh(p_i / (2 R_ii ubar_i))
//
// kClip is the exact minimiser of the separable box QP: with a diagonal R the Hamiltonian is a
// sum of 1-D convex parabolas, each minimised over its interval by clamping its vertex. The
// paper's formula (eq. 15) adds an offset gamma = (hi + lo) / 2 after clamping to a symmetric
// interval, which is wrong unless lo = -hi; we do not follow it. kTanh makes the Hamiltonian
// smooth in Vx at the price of a non-quadratic control cost.
//
// Templated on the scalar so Jets flow through it; in every case u* minimises the Hamiltonian,
// so d/dVx [Vx . B u* + g(u*)] = B u* (the envelope theorem the structured Jacobian relies on).

#ifndef XTFC_CONTROL_H_
#define XTFC_CONTROL_H_

#include <cmath>
#include <limits>
#include <string>

#include "Eigen/Core"
#include "Eigen/LU"

namespace xtfc {

enum class ControlLimitType {
  kNone,
  kClip,
  kTanh,
};

// "none", "clip" or "tanh" (case-insensitive).
bool StringToControlLimitType(std::string value, ControlLimitType* type);
const char* ControlLimitTypeToString(ControlLimitType type);

// Box bounds on u. Ignored when type is kNone.
template <int kNumControls>
struct ControlLimits {
  using Vector = Eigen::Matrix<double, kNumControls, 1>;
  ControlLimitType type = ControlLimitType::kNone;
  Vector lower = Vector::Constant(-std::numeric_limits<double>::infinity());
  Vector upper = Vector::Constant(std::numeric_limits<double>::infinity());
};

template <int kNumControls>
class ControlLaw {
 public:
  using Matrix = Eigen::Matrix<double, kNumControls, kNumControls>;

  ControlLaw() = default;
  // R must be symmetric positive definite (and diagonal when limits are on): the problem's
  // validation checks that before a ControlLaw is built.
  ControlLaw(const Matrix& control_weight, const ControlLimits<kNumControls>& limits)
      : r_(control_weight), r_inverse_(control_weight.inverse()), limits_(limits) {}

  const Matrix& control_weight() const { return r_; }
  const ControlLimits<kNumControls>& limits() const { return limits_; }

  // u = argmin_u p . u + g(u), with p = B(x)^T Vx.
  template <typename T>
  void Minimize(const T* p, T* u) const {
    using std::tanh;
    switch (limits_.type) {
      case ControlLimitType::kNone:
        for (int k = 0; k < kNumControls; ++k) {
          u[k] = T(0.0);
          for (int l = 0; l < kNumControls; ++l) u[k] -= 0.5 * r_inverse_(k, l) * p[l];
        }
        return;
      case ControlLimitType::kClip:
        for (int k = 0; k < kNumControls; ++k) {
          u[k] = -0.5 * p[k] / r_(k, k);
          if (u[k] < limits_.lower[k]) u[k] = T(limits_.lower[k]);
          if (u[k] > limits_.upper[k]) u[k] = T(limits_.upper[k]);
        }
        return;
      case ControlLimitType::kTanh:
        for (int k = 0; k < kNumControls; ++k) {
          const double ubar = limits_.upper[k];
          u[k] = -ubar * tanh(p[k] / (2.0 * r_(k, k) * ubar));
        }
        return;
    }
  }

  // g(u).
  template <typename T>
  T Cost(const T* u) const {
    using std::abs;
    using std::log1p;
    T g = T(0.0);
    if (limits_.type == ControlLimitType::kTanh) {
      for (int k = 0; k < kNumControls; ++k) {
        const double ubar = limits_.upper[k];
        const T y = abs(u[k] / ubar);
        // 2 int_0^y atanh(v) dv = (1 + y) log(1 + y) + (1 - y) log(1 - y): finite up to the
        // bound, where it is 2 log 2 (the u atanh(u) + log(1 - u^2) / 2 form is inf - inf there,
        // and a saturated u* = -ubar tanh(p) reaches the bound in floating point). Below 1e-2
        // the series y^2 + y^4/6 + y^6/15 + ... avoids the cancellation of the two logs.
        T integral;
        if (y < T(1e-2)) {
          const T y2 = y * y;
          integral = y2 * (1.0 + y2 * (1.0 / 6 + y2 * (1.0 / 15 + y2 * (1.0 / 28 + y2 / 45.0))));
        } else if (y < T(1.0)) {
          integral = (1.0 + y) * log1p(y) + (1.0 - y) * log1p(-y);
        } else {
          // On the bound (or past it by rounding): the limit, with no slope, since du*/dp
          // vanishes there in floating point too.
          integral = T(2.0 * std::log(2.0));
        }
        g += r_(k, k) * ubar * ubar * integral;
      }
      return g;
    }
    for (int k = 0; k < kNumControls; ++k) {
      for (int l = 0; l < kNumControls; ++l) g += u[k] * r_(k, l) * u[l];
    }
    return g;
  }

 private:
  Matrix r_ = Matrix::Identity();
  Matrix r_inverse_ = Matrix::Identity();
  ControlLimits<kNumControls> limits_;
};

}  // namespace xtfc

#endif  // XTFC_CONTROL_H_
