// A trained value model folded for evaluation: V and grad V in one pass over the neurons.
//
// The origin constraint's terms are fixed once beta is: with z_j = w_j . x + b_j,
//
//   V(x)      = x^T Q x - g . x - c + sum_j beta_j sigma(z_j)
//   grad V(x) = 2 Q x - g + sum_j beta_j sigma'(z_j) w_j
//
// where c = sum_j beta_j sigma(b_j), g = sum_j beta_j sigma'(b_j) w_j (0 under kValue) and
// Q = P - 1/2 sum_j beta_j sigma''(b_j) w_j w_j^T (P = 0, and no sum, without the Hessian
// constraint). sigma and sigma' share one exp per neuron, and the neurons are taken in blocks,
// in plain loops around an exp of their own (accurate to about an ulp) that the compiler
// vectorises. The result is the model's V and
// gradient up to the rounding of a different summation order and exp. C export (xtfc_export)
// writes the same constants and the same loops.
//
//   xtfc::FoldedValue folded(model);
//   double vx[n];
//   const double v = folded.Evaluate(x, vx);

#ifndef XTFC_FOLDED_VALUE_H_
#define XTFC_FOLDED_VALUE_H_

#include "Eigen/Core"
#include "xtfc/activation.h"
#include "xtfc/value_model.h"

namespace xtfc {

class FoldedValue {
 public:
  // Neurons per block of one state's pass: the block's pre-activations and activations live on
  // the stack.
  static constexpr int kBlock = 64;

  FoldedValue() = default;
  explicit FoldedValue(const ValueModel& model);

  int num_states() const { return static_cast<int>(weights_.cols()); }
  int num_hidden() const { return static_cast<int>(weights_.rows()); }
  Activation activation() const { return activation_; }
  double slope() const { return slope_; }
  const Eigen::MatrixXd& weights() const { return weights_; }  // N x n, row j = w_j
  const Eigen::VectorXd& biases() const { return biases_; }
  const Eigen::VectorXd& beta() const { return beta_; }
  const Eigen::MatrixXd& quadratic() const { return quadratic_; }  // Q
  const Eigen::VectorXd& linear() const { return linear_; }        // g
  double offset() const { return offset_; }                         // c

  // V(x); vx (n values) gets grad V(x) unless null.
  double Evaluate(const double* x, double* vx) const;

 private:
  Activation activation_ = Activation::kSwish;
  double slope_ = 1.0;
  Eigen::MatrixXd weights_;
  Eigen::VectorXd biases_;
  Eigen::VectorXd beta_;
  Eigen::MatrixXd quadratic_;
  Eigen::VectorXd linear_;
  double offset_ = 0;
};

}  // namespace xtfc

#endif  // XTFC_FOLDED_VALUE_H_
