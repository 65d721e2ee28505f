#include "xtfc/folded_value.h"

#include <algorithm>
#include <cstddef>

#include "src/inline_exp.h"

namespace xtfc {

FoldedValue::FoldedValue(const ValueModel& model)
    : activation_(model.options().activation),
      slope_(model.options().slope),
      weights_(model.weights()),
      biases_(model.biases()),
      beta_(model.beta()) {
  const int n = model.num_states();
  const OriginConstraint c = model.options().origin_constraint;
  const bool hessian = c == OriginConstraint::kValueGradientHessian;
  const bool gradient = c == OriginConstraint::kValueAndGradient || hessian;
  quadratic_ = Eigen::MatrixXd::Zero(n, n);
  if (model.quadratic().rows() == n) quadratic_ = model.quadratic();
  linear_ = Eigen::VectorXd::Zero(n);
  offset_ = 0;
  for (int j = 0; j < num_hidden(); ++j) {
    const double b = biases_[j];
    offset_ += beta_[j] * ActivationValue(activation_, slope_, b);
    if (gradient) {
      linear_ += beta_[j] * ActivationDerivative(activation_, slope_, b) * weights_.row(j).transpose();
    }
    if (hessian) {
      quadratic_ -= 0.5 * beta_[j] * ActivationSecondDerivative(activation_, slope_, b) *
                    weights_.row(j).transpose() * weights_.row(j);
    }
  }
  quadratic_ = 0.5 * (quadratic_ + quadratic_.transpose()).eval();
}

namespace {

// The neurons' pass of one state is compiled for AVX-512, AVX2 and baseline x86-64, and the
// best the processor has is chosen when the program starts: a generic x86-64 build would
// otherwise run it two doubles at a time.
#if defined(__GNUC__) && defined(__x86_64__) && defined(__GLIBC__)
#define XTFC_TARGET_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define XTFC_TARGET_CLONES
#endif

constexpr int kBlock = FoldedValue::kBlock;
constexpr int kLanes = 8;  // partial sums of the gradient's dot products

// Adds sum_j beta_j sigma(z_j) to *value and, unless g is null, sum_j beta_j sigma'(z_j) w_j to
// g. weights is N x n column-major, so that a block reads each component of w contiguously.
// Plain loops without calls, so that the compiler vectorises each of them.
XTFC_TARGET_CLONES
void NeuronPass(const double* weights, const double* biases, const double* beta, int n,
                int num_hidden, double slope, bool tanh, const double* x, double* value,
                double* g) {
  using E = internal::InlineExp<double>;
  double z[kBlock], a[kBlock], s[kBlock], d[kBlock], sv[kBlock] = {};
  const double scale = tanh ? -2.0 * slope : -slope;
  for (int j0 = 0; j0 < num_hidden; j0 += kBlock) {
    const int len = std::min(kBlock, num_hidden - j0);
    for (int j = 0; j < len; ++j) z[j] = biases[j0 + j];
    for (int i = 0; i < n; ++i) {
      const double xi = x[i];
      const double* w = weights + static_cast<std::ptrdiff_t>(i) * num_hidden + j0;
      for (int j = 0; j < len; ++j) z[j] += w[j] * xi;
    }
    for (int j = 0; j < len; ++j) a[j] = std::clamp(scale * z[j], -E::kLimit, E::kLimit);
    const double* b = beta + j0;
    if (tanh) {
      // q = 1 / (1 + exp(-2 slope z)), tanh(slope z) = 2 q - 1.
      for (int j = 0; j < len; ++j) {
        const double q = 2.0 / (1.0 + internal::ExpInRange(a[j])) - 1.0;
        s[j] = b[j] * q;
        d[j] = b[j] * slope * (1.0 - q * q);
      }
    } else {
      for (int j = 0; j < len; ++j) {
        const double q = 1.0 / (1.0 + internal::ExpInRange(a[j]));
        s[j] = b[j] * z[j] * q;
        d[j] = b[j] * q * (1.0 + slope * z[j] * (1.0 - q));
      }
    }
    for (int j = 0; j < len; ++j) sv[j] += s[j];
    if (g == nullptr) continue;
    const int whole = len / kLanes * kLanes;
    for (int i = 0; i < n; ++i) {
      const double* w = weights + static_cast<std::ptrdiff_t>(i) * num_hidden + j0;
      double partial[kLanes] = {};
      for (int j = 0; j < whole; j += kLanes) {
        for (int l = 0; l < kLanes; ++l) partial[l] += d[j + l] * w[j + l];
      }
      for (int j = whole; j < len; ++j) partial[0] += d[j] * w[j];
      for (int l = 0; l < kLanes; ++l) g[i] += partial[l];
    }
  }
  for (int j = 0; j < kBlock; ++j) *value += sv[j];
}

}  // namespace

double FoldedValue::Evaluate(const double* x, double* vx) const {
  const int n = num_states();
  const Eigen::Map<const Eigen::VectorXd> state(x, n);
  double v = 0;
  for (int i = 0; i < n; ++i) {
    double qx = 0;
    for (int k = 0; k < n; ++k) qx += quadratic_(i, k) * x[k];
    v += x[i] * qx;
  }
  v -= linear_.dot(state) + offset_;
  if (vx != nullptr) {
    Eigen::Map<Eigen::VectorXd> g(vx, n);
    g.noalias() = 2.0 * quadratic_ * state;
    g -= linear_;
  }
  NeuronPass(weights_.data(), biases_.data(), beta_.data(), n, num_hidden(), slope_,
             activation_ == Activation::kTanh, x, &v, vx);
  return v;
}

}  // namespace xtfc
