#include "xtfc/value_model.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

namespace xtfc {

bool ValueModelOptions::IsValid(std::string* error) const {
  std::ostringstream out;
  if (num_hidden < 0) {
    out << "num_hidden must be positive (or 0: from the dimension), got " << num_hidden;
  } else if (!(std::isfinite(slope) && slope > 0)) {
    out << "slope must be positive and finite, got " << slope;
  } else if (!(std::isfinite(weight_scale) && weight_scale >= 0)) {
    out << "weight_scale must be positive and finite (or 0: from the dimension), got "
        << weight_scale;
  } else if (!(std::isfinite(bias_scale) && bias_scale >= 0)) {
    out << "bias_scale must be non-negative and finite, got " << bias_scale;
  } else if (!(std::isfinite(spline_spacing) && spline_spacing >= 0)) {
    out << "spline_spacing must be positive and finite (or 0: from the dimension), got "
        << spline_spacing;
  } else if (basis == Basis::kSpline &&
             origin_constraint != OriginConstraint::kValueGradientHessian) {
    // Its warm start is beta = 0, which is the LQR value only with the Hessian pinned.
    out << "basis: spline needs origin_constraint value_gradient_hessian, got "
        << OriginConstraintToString(origin_constraint);
  } else {
    return true;
  }
  *error = out.str();
  return false;
}

int DefaultNumHidden(int num_states) {
  CHECK_GT(num_states, 0);
  // Past six states 1000 neurons are too few for the chain's quartic value (its degree <= 4
  // monomials number 495 at eight states, 1001 at ten); capped at 3000, where the dense algebra
  // (M N^2 = 10 N^3) keeps a ten-state solve within minutes (README, "Defaults that follow the
  // dimension").
  constexpr int kByDimension[] = {100, 100, 100, 200, 400, 600, 1000, 2000, 2000};
  return num_states < 9 ? kByDimension[num_states] : 3000;
}

double DefaultWeightScale(int num_states) {
  CHECK_GT(num_states, 0);
  constexpr double kByDimension[] = {0.5, 0.5, 0.5, 0.5, 0.125, 0.0625, 0.03125, 0.0078125,
                                     0.0078125};
  return num_states < 9 ? kByDimension[num_states] : 0.00390625;
}

double DefaultSplineSpacing(int num_states) {
  CHECK_GT(num_states, 0);
  constexpr double kByDimension[] = {0.01, 0.01, 0.025, 0.1, 0.25};
  return num_states <= kMaxSplineStates ? kByDimension[num_states] : 0.25;
}

ValueModelOptions ValueModelOptions::ForDimension(int num_states) const {
  ValueModelOptions options = *this;
  if (options.spline_spacing == 0) options.spline_spacing = DefaultSplineSpacing(num_states);
  if (options.num_hidden == 0) options.num_hidden = DefaultNumHidden(num_states);
  if (options.weight_scale == 0) options.weight_scale = DefaultWeightScale(num_states);
  return options;
}

ValueModel::ValueModel(const ValueModelOptions& given, const Eigen::VectorXd& input_scale)
    : options_(given.ForDimension(static_cast<int>(input_scale.size()))) {
  CHECK(options_.basis == Basis::kNeurons) << "a spline model is built on its grid";
  const int n = static_cast<int>(input_scale.size());
  const ValueModelOptions& options = options_;
  const int num_hidden = options.num_hidden;
  CHECK_GT(n, 0);
  CHECK_GT(num_hidden, 0);
  // mt19937_64 and a fixed draw order (w row by row, then b) make the draw a function of the
  // seed alone.
  std::mt19937_64 engine(options.seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  weights_.resize(num_hidden, n);
  biases_.resize(num_hidden);
  for (int j = 0; j < num_hidden; ++j) {
    for (int i = 0; i < n; ++i) {
      CHECK_GT(input_scale[i], 0.0);
      weights_(j, i) = options.weight_scale * unit(engine) / input_scale[i];
    }
  }
  for (int j = 0; j < num_hidden; ++j) biases_[j] = options.bias_scale * unit(engine);
  beta_ = Eigen::VectorXd::Zero(num_hidden);
  quadratic_ = Eigen::MatrixXd::Zero(n, n);
  CacheOriginTerms();
}

ValueModel::ValueModel(const ValueModelOptions& options, const Eigen::MatrixXd& weights,
                       const Eigen::VectorXd& biases, const Eigen::VectorXd& beta)
    : options_(options), weights_(weights), biases_(biases), beta_(beta) {
  CHECK(options.basis == Basis::kNeurons) << "a spline model is built on its grid";
  CHECK_EQ(weights.rows(), biases.size());
  CHECK_EQ(weights.rows(), beta.size());
  options_.num_hidden = static_cast<int>(weights.rows());
  quadratic_ = Eigen::MatrixXd::Zero(weights.cols(), weights.cols());
  CacheOriginTerms();
}

ValueModel::ValueModel(const ValueModelOptions& options, const SplineGrid& grid)
    : ValueModel(options, grid, Eigen::VectorXd::Zero(grid.num_coefficients())) {}

ValueModel::ValueModel(const ValueModelOptions& options, const SplineGrid& grid,
                       const Eigen::VectorXd& beta)
    : options_(options), beta_(beta), grid_(grid) {
  CHECK(options.basis == Basis::kSpline);
  const int n = grid.num_states();
  CHECK_GT(n, 0);
  CHECK_EQ(beta.size(), grid.num_coefficients());
  options_.num_hidden = grid.num_coefficients();
  weights_.resize(0, n);
  quadratic_ = Eigen::MatrixXd::Zero(n, n);
  CacheOriginTerms();
}

void ValueModel::CacheOriginTerms() {
  if (is_spline()) {
    const OriginConstraint c = options_.origin_constraint;
    const bool hessian = c == OriginConstraint::kValueGradientHessian;
    const bool gradient = c == OriginConstraint::kValueAndGradient || hessian;
    const int n = num_states();
    const std::vector<double> origin(n, 0.0);
    grid_.ForEachLocalWithHessian(origin.data(), [&](int index, double value, const double* g,
                                                     const double* h) {
      origin_index_.push_back(index);
      origin_value_.push_back(value);
      for (int i = 0; i < n; ++i) origin_gradient_.push_back(gradient ? g[i] : 0.0);
      for (int i = 0; i < n * n; ++i) origin_hessian_.push_back(hessian ? h[i] : 0.0);
    });
    return;
  }
  const int num_hidden = this->num_hidden();
  sigma_at_origin_.resize(num_hidden);
  slope_at_origin_.resize(num_hidden);
  curvature_at_origin_.resize(num_hidden);
  const OriginConstraint c = options_.origin_constraint;
  const bool hessian = c == OriginConstraint::kValueGradientHessian;
  const bool gradient = c == OriginConstraint::kValueAndGradient || hessian;
  const Activation a = options_.activation;
  const double s = options_.slope;
  for (int j = 0; j < num_hidden; ++j) {
    sigma_at_origin_[j] = ActivationValue(a, s, biases_[j]);
    slope_at_origin_[j] = gradient ? ActivationDerivative(a, s, biases_[j]) : 0.0;
    curvature_at_origin_[j] = hessian ? ActivationSecondDerivative(a, s, biases_[j]) : 0.0;
  }
}

void ValueModel::SplineOriginTerms(double* value, double* gradient, double* hessian) const {
  const int n = num_states();
  *value = 0;
  std::fill(gradient, gradient + n, 0.0);
  std::fill(hessian, hessian + n * n, 0.0);
  for (size_t k = 0; k < origin_index_.size(); ++k) {
    const double c = beta_[origin_index_[k]];
    *value += c * origin_value_[k];
    for (int i = 0; i < n; ++i) gradient[i] += c * origin_gradient_[k * n + i];
    for (int i = 0; i < n * n; ++i) hessian[i] += c * origin_hessian_[k * n * n + i];
  }
}

void ValueModel::SparseFeatures(const double* x, std::vector<int>* indices,
                                std::vector<double>* values,
                                std::vector<double>* gradients) const {
  CHECK(is_spline());
  const int n = num_states();
  indices->clear();
  values->clear();
  gradients->clear();
  grid_.ForEachLocal(x, x, [&](int index, double value, const double* g) {
    indices->push_back(index);
    values->push_back(value);
    gradients->insert(gradients->end(), g, g + n);
  });
  // Minus each origin spline's Taylor polynomial, merged into x's own entry where the two share a
  // coefficient (near the origin).
  const size_t local = indices->size();
  for (size_t k = 0; k < origin_index_.size(); ++k) {
    const double* g0 = &origin_gradient_[k * n];
    const double* h0 = &origin_hessian_[k * n * n];
    double taylor = origin_value_[k];
    double taylor_gradient[kMaxSplineStates];
    for (int i = 0; i < n; ++i) {
      double hx = 0;
      for (int j = 0; j < n; ++j) hx += h0[i * n + j] * x[j];
      taylor += x[i] * (g0[i] + 0.5 * hx);
      taylor_gradient[i] = g0[i] + hx;
    }
    const auto end = indices->begin() + local;
    const auto found = std::find(indices->begin(), end, origin_index_[k]);
    size_t at = static_cast<size_t>(found - indices->begin());
    if (found == end) {
      at = indices->size();
      indices->push_back(origin_index_[k]);
      values->push_back(0.0);
      gradients->insert(gradients->end(), n, 0.0);
    }
    (*values)[at] -= taylor;
    for (int i = 0; i < n; ++i) (*gradients)[at * n + i] -= taylor_gradient[i];
  }
}

void ValueModel::Features(const double* x, double* phi) const {
  if (is_spline()) {
    std::fill(phi, phi + num_hidden(), 0.0);
    std::vector<int> indices;
    std::vector<double> values, gradients;
    SparseFeatures(x, &indices, &values, &gradients);
    for (size_t k = 0; k < indices.size(); ++k) phi[indices[k]] += values[k];
    return;
  }
  for (int j = 0; j < num_hidden(); ++j) {
    const double z = PreActivation(j, x);
    const double wx = z - biases_[j];
    phi[j] = ActivationValue(options_.activation, options_.slope, z) - sigma_at_origin_[j] -
             wx * (slope_at_origin_[j] + 0.5 * curvature_at_origin_[j] * wx);
  }
}

double ValueModel::RoundingScale(const double* x) const {
  double scale = std::abs(QuadraticValue(x));
  if (is_spline()) {
    const int n = num_states();
    grid_.ForEachLocal(x, x, [&](int index, double value, const double*) {
      scale += std::abs(beta_[index] * value);
    });
    for (size_t k = 0; k < origin_index_.size(); ++k) {
      double terms = std::abs(origin_value_[k]);
      for (int i = 0; i < n; ++i) {
        double hx = 0;
        for (int j = 0; j < n; ++j) hx += origin_hessian_[k * n * n + i * n + j] * x[j];
        terms += std::abs(origin_gradient_[k * n + i] * x[i]) + 0.5 * std::abs(hx * x[i]);
      }
      scale += std::abs(beta_[origin_index_[k]]) * terms;
    }
    return scale;
  }
  for (int j = 0; j < num_hidden(); ++j) {
    const double z = PreActivation(j, x);
    const double wx = z - biases_[j];
    scale += std::abs(beta_[j]) *
             (std::abs(ActivationValue(options_.activation, options_.slope, z)) +
              std::abs(sigma_at_origin_[j]) + std::abs(slope_at_origin_[j] * wx) +
              0.5 * std::abs(curvature_at_origin_[j]) * wx * wx);
  }
  return scale;
}

void ValueModel::FeatureSlopes(const double* x, double* d) const {
  CHECK(!is_spline()) << "a spline's features are not ridge functions: use SparseFeatures";
  // The pre-activations column by column, contiguous so that it vectorises (the collocation set
  // recomputes these per point and evaluation where it does not cache them), summed in
  // PreActivation's order so that the slopes are the same to the last bit.
  const int num = num_hidden();
  for (int j = 0; j < num; ++j) d[j] = biases_[j];
  for (int i = 0; i < num_states(); ++i) {
    const double* w = weights_.col(i).data();
    const double xi = x[i];
    for (int j = 0; j < num; ++j) d[j] += w[j] * xi;
  }
  for (int j = 0; j < num; ++j) {
    const double z = d[j];
    d[j] = ActivationDerivative(options_.activation, options_.slope, z) - slope_at_origin_[j] -
           curvature_at_origin_[j] * (z - biases_[j]);
  }
}

}  // namespace xtfc
