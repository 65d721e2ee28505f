#include "xtfc/folded_value.h"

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

double FoldedValue::Evaluate(const double* x, double* vx) const {
  using Block = Eigen::Array<double, Eigen::Dynamic, 1, 0, kBlock, 1>;
  const int n = num_states();
  const int num_hidden = this->num_hidden();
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
  for (int j0 = 0; j0 < num_hidden; j0 += kBlock) {
    const int len = std::min(kBlock, num_hidden - j0);
    Block z(len);
    z.matrix().noalias() = weights_.middleRows(j0, len) * state;
    z += biases_.segment(j0, len).array();
    Block sigma(len), slope(len);
    Activate(z, &sigma, &slope);
    v += (beta_.segment(j0, len).array() * sigma).sum();
    if (vx != nullptr) {
      Block d = beta_.segment(j0, len).array() * slope;
      Eigen::Map<Eigen::VectorXd>(vx, n).noalias() +=
          weights_.middleRows(j0, len).transpose() * d.matrix();
    }
  }
  return v;
}

void FoldedValue::EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states,
                                Eigen::VectorXd* values, Eigen::MatrixXd* gradients) const {
  // Columns per pass: few enough that the N x columns pre-activations, sigma and sigma' stay in
  // cache between the passes the activation makes over them; with hundreds of columns the batch
  // is bound by memory, not by the products.
  constexpr int kColumns = 16;
  const int n = num_states();
  const int count = static_cast<int>(states.cols());
  values->resize(count);
  if (gradients != nullptr) gradients->resize(n, count);
  Eigen::MatrixXd z, sigma, slope;
  for (int c0 = 0; c0 < count; c0 += kColumns) {
    const int len = std::min(kColumns, count - c0);
    const auto x = states.middleCols(c0, len);
    z.noalias() = weights_ * x;
    z.colwise() += biases_;
    sigma.resize(z.rows(), len);
    slope.resize(z.rows(), len);
    auto s = sigma.array();
    auto d = slope.array();
    Activate(z.array(), &s, &d);
    const Eigen::MatrixXd qx = quadratic_ * x;
    values->segment(c0, len) = (sigma.transpose() * beta_).array() +
                               (x.array() * qx.array()).colwise().sum().transpose() -
                               (x.transpose() * linear_).array() - offset_;
    if (gradients != nullptr) {
      slope.array().colwise() *= beta_.array();
      auto g = gradients->middleCols(c0, len);
      g.noalias() = weights_.transpose() * slope;
      g += 2.0 * qx;
      g.colwise() -= linear_;
    }
  }
}

}  // namespace xtfc
