// The X-TFC value model: a constrained expression around a random-feature ELM.
//
//   eta(x) = sum_j beta_j sigma(w_j . x + b_j)                          (paper, eq. 17)
//   V(x)   = eta(x) - eta(0)                         origin_constraint = kValue   (eq. 16)
//   V(x)   = eta(x) - eta(0) - grad eta(0) . x       origin_constraint = kValueAndGradient
//   V(x)   = x^T P x + eta(x) - T2[eta](x)           origin_constraint = kValueGradientHessian
//
// where T2[eta] is eta's second-order Taylor polynomial at 0 and P the model's quadratic()
// (the solver sets the LQR Riccati solution). Invariants, for every beta: V(0) = 0 exactly; with
// kValueAndGradient also grad V(0) = 0, so u*(0) = 0 and the origin stays an equilibrium of the
// learned closed loop; with kValueGradientHessian also d^2V/dx^2(0) = 2 P, the Hessian of every
// value function that is twice differentiable at 0 (the HJB linearised there is the Riccati
// equation), so V is exact to second order at the origin, where relative errors are largest.
// V is affine in beta: V(x) = x^T P x + phi(x) . beta with constrained features phi_j(x) and
// P = 0 unless set; dphi_j/dx = d_j(x) w_j, so a point's whole gradient information is the N
// numbers d_j(x) (FeatureSlopes) and the fixed 2 P x.
//
// The input weights w_j and biases b_j are drawn once, uniformly, from options.seed and stay
// fixed; beta is the only parameter block Ceres sees. Inputs are scaled by the domain's half
// widths, so weight_scale means the same for every problem.
//
// With options.basis = Basis::kSpline, eta is instead a tensor-product cubic B-spline on a grid
// over the training box (spline_grid.h), beta its coefficients, and the same constrained
// expression holds: V(x) = x^T P x + eta(x) - T2[eta](x), with kValueGradientHessian only (its
// warm start is beta = 0, the LQR value). A spline is local: each point touches 4^n coefficients, so a step of the refinement is
// a sparse solve, and the grid resolves where u* switches between bounds, which random smooth
// features fit slowly (README, "The spline basis"). weights() and biases() are then empty, and
// num_hidden() is the number of coefficients.
//
//   xtfc::ValueModelOptions options;
//   options.num_hidden = 200;
//   xtfc::ValueModel model(options, input_scale);   // input_scale: n half widths
//   *model.mutable_beta() = ...;                     // from the solver
//   double v = model.Value(x);

#ifndef XTFC_VALUE_MODEL_H_
#define XTFC_VALUE_MODEL_H_

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "ceres/jet.h"
#include "glog/logging.h"
#include "xtfc/activation.h"
#include "xtfc/spline_grid.h"

namespace xtfc {

enum class OriginConstraint {
  kValue,             // V(0) = 0 (the paper)
  kValueAndGradient,  // V(0) = 0 and grad V(0) = 0
  kValueGradientHessian,  // also d^2V/dx^2(0) = 2 quadratic()
};

// The basis eta is written in.
enum class Basis {
  kNeurons,  // random swish-family features (the paper)
  kSpline,   // tensor-product cubic B-splines, for up to kMaxSplineStates states
};
// "neurons" or "spline" (case-insensitive).
bool StringToBasis(std::string value, Basis* basis);
const char* BasisToString(Basis basis);

// "value", "value_and_gradient" or "value_gradient_hessian" (case-insensitive).
bool StringToOriginConstraint(std::string value, OriginConstraint* constraint);
const char* OriginConstraintToString(OriginConstraint constraint);

// The neurons and the weight scale a problem of num_states states gets where ValueModelOptions
// leaves them at 0 (README, "Defaults that follow the dimension"): the number of features a
// smooth value needs grows with n, and the scale falls with it, so that the features vary
// slowly enough for the collocation points, sparse in many dimensions, to pin them down.
int DefaultNumHidden(int num_states);
double DefaultWeightScale(int num_states);
// The spline's cell width relative to the half widths: fine enough to resolve where a bound
// switches in one or two states, coarser above, where a point's 4^n coefficients and the
// domain's (2/spacing)^n cells make each sparse step far costlier (README, "The spline basis").
double DefaultSplineSpacing(int num_states);

struct ValueModelOptions {
  Basis basis = Basis::kNeurons;
  // Spline basis: the cell width along each axis, relative to the domain's half width along it;
  // 0: DefaultSplineSpacing(n). The grid spans the training box; halving the width multiplies
  // the coefficients by 2^n.
  double spline_spacing = 0;

  // Hidden neurons N; 0: DefaultNumHidden(n). More neurons lower the attainable residual until
  // the feature matrix becomes numerically rank deficient; the LM cost grows as N^2 per point
  // (README, Results).
  int num_hidden = 0;
  Activation activation = Activation::kSwish;
  // The s in sigma(z) = z * sigmoid(s z) (or tanh(s z)).
  double slope = 1.0;
  // w_ji ~ U(-weight_scale, weight_scale) / half_width_i; b_j ~ U(-bias_scale, bias_scale);
  // 0: DefaultWeightScale(n). Smooth value functions (near-quadratic ones above all) want small
  // weights: 0.5 beat 0.25 and 1 on the paper's problems; biases spread over [-2, 2] make the
  // features less alike.
  double weight_scale = 0;
  double bias_scale = 2.0;
  // The Hessian at 0 pinned to the LQR value: better or equal verified accuracy on every limited
  // or non-quadratic case measured (README, "Accuracy without a closed form").
  OriginConstraint origin_constraint = OriginConstraint::kValueGradientHessian;
  // Seed of the draw of w and b.
  uint64_t seed = 1;

  bool IsValid(std::string* error) const;
  // These options with num_hidden and weight_scale left at 0 replaced by the n-state defaults.
  ValueModelOptions ForDimension(int num_states) const;
};

class ValueModel {
 public:
  ValueModel() = default;
  // Draws w and b from options.seed. input_scale holds the n positive half widths of the domain.
  // A num_hidden or weight_scale of 0 takes DefaultNumHidden(n) or DefaultWeightScale(n).
  ValueModel(const ValueModelOptions& options, const Eigen::VectorXd& input_scale);
  // Rebuilds a model from its parts (a saved model). weights is N x n, row j = w_j (already
  // divided by the input scale).
  ValueModel(const ValueModelOptions& options, const Eigen::MatrixXd& weights,
             const Eigen::VectorXd& biases, const Eigen::VectorXd& beta);
  // A spline model on grid (options.basis must be kSpline), with beta = 0 or the given
  // coefficients (grid.num_coefficients() of them).
  ValueModel(const ValueModelOptions& options, const SplineGrid& grid);
  ValueModel(const ValueModelOptions& options, const SplineGrid& grid,
             const Eigen::VectorXd& beta);

  int num_states() const { return static_cast<int>(weights_.cols()); }
  // Neurons, or the spline's coefficients: the size of beta.
  int num_hidden() const {
    return is_spline() ? grid_.num_coefficients() : static_cast<int>(weights_.rows());
  }
  Basis basis() const { return options_.basis; }
  bool is_spline() const { return options_.basis == Basis::kSpline; }
  // The spline's grid (empty for neurons).
  const SplineGrid& grid() const { return grid_; }
  const ValueModelOptions& options() const { return options_; }
  const Eigen::MatrixXd& weights() const { return weights_; }
  const Eigen::VectorXd& biases() const { return biases_; }
  const Eigen::VectorXd& beta() const { return beta_; }
  Eigen::VectorXd* mutable_beta() { return &beta_; }
  // The fixed quadratic part P of V (n x n, symmetric; zero unless set).
  const Eigen::MatrixXd& quadratic() const { return quadratic_; }
  void set_quadratic(const Eigen::MatrixXd& p) {
    CHECK_EQ(p.rows(), num_states());
    CHECK_EQ(p.cols(), num_states());
    quadratic_ = 0.5 * (p + p.transpose());
  }
  // 2 P x: the quadratic part's gradient, n values.
  void QuadraticGradient(const double* x, double* g) const {
    const Eigen::Map<const Eigen::VectorXd> state(x, num_states());
    Eigen::Map<Eigen::VectorXd>(g, num_states()) = 2.0 * quadratic_ * state;
  }

  // phi(x), N values: V(x) = phi(x) . beta.
  void Features(const double* x, double* phi) const;
  // d(x), N values: dphi_j/dx = d_j(x) w_j, so Vx = W^T (d .* beta). Neurons only.
  void FeatureSlopes(const double* x, double* d) const;
  // The spline's nonzero features at x: the coefficients' indices, phi and dphi/dx (n values per
  // index, row after row); at most 2 * 4^n of them (x's own and the origin's).
  void SparseFeatures(const double* x, std::vector<int>* indices, std::vector<double>* values,
                      std::vector<double>* gradients) const;
  // sum_j |beta_j| (|sigma(z_j)| + |sigma(b_j)| + |sigma'(b_j) w_j.x| + |sigma''(b_j) (w_j.x)^2| / 2)
  // (+ |x^T P x|): the size of the terms whose rounding V's value carries. Times machine epsilon,
  // a first-order bound of V's rounding error.
  double RoundingScale(const double* x) const;

  // V(x) and Vx(x) for the current beta; T may be a Jet in x (the linearisation at the origin).
  template <typename T>
  T Value(const T* x) const;
  template <typename T>
  void Gradient(const T* x, T* vx) const;

  // Vx(x) by forward-mode autodiff of V along x (Jets of size kNumStates through sigma), for a
  // beta of scalar type T: the design card's path, independent of the closed-form sigma'.
  // Neurons only.
  template <int kNumStates, typename T>
  void GradientByAutoDiff(const double* x, const T* beta, T* vx) const;

 private:
  template <typename T>
  T PreActivation(int j, const T* x) const {
    T z = T(biases_[j]);
    for (int i = 0; i < num_states(); ++i) z += weights_(j, i) * x[i];
    return z;
  }
  void CacheOriginTerms();
  // The spline's Taylor terms at the origin for the current beta: T2[eta](x) =
  // value + gradient . x + x^T hessian x / 2, the parts the origin constraint removes (zero
  // where it keeps them). hessian is n x n row-major.
  void SplineOriginTerms(double* value, double* gradient, double* hessian) const;
  template <typename T>
  T SplineValue(const T* x) const;
  template <typename T>
  void SplineGradient(const T* x, T* vx) const;

  ValueModelOptions options_;
  Eigen::MatrixXd weights_;  // N x n
  Eigen::VectorXd biases_;   // N
  Eigen::VectorXd beta_;     // N
  // x^T P x with Jets or doubles.
  template <typename T>
  T QuadraticValue(const T* x) const {
    T v = T(0.0);
    for (int i = 0; i < num_states(); ++i) {
      for (int k = 0; k < num_states(); ++k) v += quadratic_(i, k) * x[i] * x[k];
    }
    return v;
  }

  // sigma(b_j), sigma'(b_j) under kValueAndGradient and kValueGradientHessian (else 0), and
  // sigma''(b_j) under kValueGradientHessian (else 0): the constrained terms.
  Eigen::VectorXd sigma_at_origin_;
  Eigen::VectorXd slope_at_origin_;
  Eigen::VectorXd curvature_at_origin_;
  Eigen::MatrixXd quadratic_;  // n x n

  SplineGrid grid_;
  // The origin's 4^n splines: coefficient index, value, gradient (n) and Hessian (n x n), each
  // zero where the origin constraint leaves that order alone.
  std::vector<int> origin_index_;
  std::vector<double> origin_value_;
  std::vector<double> origin_gradient_;
  std::vector<double> origin_hessian_;
};

namespace internal {
// The scalar part of x (for a Jet, its value): the spline's cell is chosen on it.
inline double ScalarPart(double x) { return x; }
template <typename T, int N>
double ScalarPart(const ceres::Jet<T, N>& x) {
  return ScalarPart(x.a);
}
}  // namespace internal

template <typename T>
T ValueModel::SplineValue(const T* x) const {
  const int n = num_states();
  double scalar[kMaxSplineStates];
  for (int i = 0; i < n; ++i) scalar[i] = internal::ScalarPart(x[i]);
  T v = QuadraticValue(x);
  grid_.ForEachLocal(x, scalar, [&](int index, const T& value, const T*) {
    v += beta_[index] * value;
  });
  double s0, g0[kMaxSplineStates], h0[kMaxSplineStates * kMaxSplineStates];
  SplineOriginTerms(&s0, g0, h0);
  T taylor = T(s0);
  for (int i = 0; i < n; ++i) {
    T hx = T(0.0);
    for (int k = 0; k < n; ++k) hx += h0[i * n + k] * x[k];
    taylor += x[i] * (g0[i] + 0.5 * hx);
  }
  return v - taylor;
}

template <typename T>
void ValueModel::SplineGradient(const T* x, T* vx) const {
  const int n = num_states();
  double scalar[kMaxSplineStates];
  for (int i = 0; i < n; ++i) scalar[i] = internal::ScalarPart(x[i]);
  double s0, g0[kMaxSplineStates], h0[kMaxSplineStates * kMaxSplineStates];
  SplineOriginTerms(&s0, g0, h0);
  for (int i = 0; i < n; ++i) {
    vx[i] = T(-g0[i]);
    for (int k = 0; k < n; ++k) vx[i] += (2.0 * quadratic_(i, k) - h0[i * n + k]) * x[k];
  }
  grid_.ForEachLocal(x, scalar, [&](int index, const T&, const T* gradient) {
    for (int i = 0; i < n; ++i) vx[i] += beta_[index] * gradient[i];
  });
}

template <typename T>
T ValueModel::Value(const T* x) const {
  if (is_spline()) return SplineValue(x);
  const Activation a = options_.activation;
  const double s = options_.slope;
  T v = QuadraticValue(x);
  for (int j = 0; j < num_hidden(); ++j) {
    const T z = PreActivation(j, x);
    const T wx = z - biases_[j];
    v += beta_[j] * (ActivationValue(a, s, z) - sigma_at_origin_[j] -
                     wx * (slope_at_origin_[j] + 0.5 * curvature_at_origin_[j] * wx));
  }
  return v;
}

template <typename T>
void ValueModel::Gradient(const T* x, T* vx) const {
  if (is_spline()) {
    SplineGradient(x, vx);
    return;
  }
  const Activation a = options_.activation;
  const double s = options_.slope;
  for (int i = 0; i < num_states(); ++i) {
    vx[i] = T(0.0);
    for (int k = 0; k < num_states(); ++k) vx[i] += 2.0 * quadratic_(i, k) * x[k];
  }
  for (int j = 0; j < num_hidden(); ++j) {
    const T z = PreActivation(j, x);
    const T d = beta_[j] * (ActivationDerivative(a, s, z) - slope_at_origin_[j] -
                            curvature_at_origin_[j] * (z - biases_[j]));
    for (int i = 0; i < num_states(); ++i) vx[i] += d * weights_(j, i);
  }
}

template <int kNumStates, typename T>
void ValueModel::GradientByAutoDiff(const double* x, const T* beta, T* vx) const {
  CHECK_EQ(kNumStates, num_states());
  CHECK(!is_spline());
  using XJet = ceres::Jet<double, kNumStates>;
  XJet xj[kNumStates];
  for (int i = 0; i < kNumStates; ++i) xj[i] = XJet(x[i], i);
  const Activation a = options_.activation;
  const double s = options_.slope;
  // The quadratic part does not depend on beta: its gradient enters as a constant.
  const XJet quadratic = QuadraticValue(xj);
  for (int i = 0; i < kNumStates; ++i) vx[i] = T(quadratic.v[i]);
  for (int j = 0; j < num_hidden(); ++j) {
    const XJet z = PreActivation(j, xj);
    const XJet wx = z - biases_[j];
    const XJet phi = ActivationValue(a, s, z) - sigma_at_origin_[j] -
                     wx * (slope_at_origin_[j] + 0.5 * curvature_at_origin_[j] * wx);
    for (int i = 0; i < kNumStates; ++i) vx[i] += beta[j] * phi.v[i];
  }
}

}  // namespace xtfc

#endif  // XTFC_VALUE_MODEL_H_
