#include "xtfc/value_model.h"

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

ValueModelOptions ValueModelOptions::ForDimension(int num_states) const {
  ValueModelOptions options = *this;
  if (options.num_hidden == 0) options.num_hidden = DefaultNumHidden(num_states);
  if (options.weight_scale == 0) options.weight_scale = DefaultWeightScale(num_states);
  return options;
}

ValueModel::ValueModel(const ValueModelOptions& given, const Eigen::VectorXd& input_scale)
    : options_(given.ForDimension(static_cast<int>(input_scale.size()))) {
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
  CHECK_EQ(weights.rows(), biases.size());
  CHECK_EQ(weights.rows(), beta.size());
  options_.num_hidden = static_cast<int>(weights.rows());
  quadratic_ = Eigen::MatrixXd::Zero(weights.cols(), weights.cols());
  CacheOriginTerms();
}

void ValueModel::CacheOriginTerms() {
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

void ValueModel::Features(const double* x, double* phi) const {
  for (int j = 0; j < num_hidden(); ++j) {
    const double z = PreActivation(j, x);
    const double wx = z - biases_[j];
    phi[j] = ActivationValue(options_.activation, options_.slope, z) - sigma_at_origin_[j] -
             wx * (slope_at_origin_[j] + 0.5 * curvature_at_origin_[j] * wx);
  }
}

double ValueModel::RoundingScale(const double* x) const {
  double scale = std::abs(QuadraticValue(x));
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
