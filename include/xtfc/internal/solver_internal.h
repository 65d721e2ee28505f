// Private to xtfc: the machinery behind solver.h's steps (Ceres callbacks, the regularised
// least-squares kernel, the HJB cost, the linear value-data rows, the solve's thresholds). It is
// installed only because solver.h's templates use it; nothing here is API. solver.h includes it
// after its public types.

#ifndef XTFC_INTERNAL_SOLVER_INTERNAL_H_
#define XTFC_INTERNAL_SOLVER_INTERNAL_H_

#include <chrono>
#include <cmath>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "ceres/cost_function.h"
#include "ceres/iteration_callback.h"
#include "xtfc/hjb_residual.h"
#include "xtfc/lqr.h"
#include "xtfc/rollout_costs.h"
#include "xtfc/value_model.h"

namespace xtfc {

namespace internal {

class Stopwatch {
 public:
  Stopwatch() : start_(std::chrono::steady_clock::now()) {}
  double Seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

// min ||A x - b||^2 + mu ||x||^2 + floor ||S x||^2 by Householder QR of the stacked system
// [A; D] (LAPACK dgels), where S scales A's columns to unit norm: floor is a damping relative to
// the columns' size, as Ceres' Jacobi scaling makes its LM diagonal. *stacked is
// (rows + cols) x cols with A in its first rows, so the caller fills it in place and no copy of
// the large matrix is made; it is overwritten. Returns false with a reason if LAPACK fails.
// If residual_norm is given it gets ||[A; D] x - [b; 0]||, which dgels leaves in the right-hand
// side's tail: the fit's misfit (plus the small damping term) without re-evaluating A.
// If factor is given it gets the QR's R and the column scales S: the whitening of A (whitening.h).
bool RegularizedLeastSquares(Eigen::MatrixXd* stacked, const Eigen::VectorXd& b, double mu,
                             double floor, Eigen::VectorXd* x, std::string* error,
                             double* residual_norm = nullptr, Whitening* factor = nullptr);

// Half widths of the domain: the inputs' scale for the weight draw.
Eigen::VectorXd InputScale(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper);

// 1/2 the Hessian at 0 of the problem's value function: the LQR Riccati solution P. It is that
// Hessian when V is twice differentiable at 0, which needs the control limits strictly around 0
// (a limit at 0 is active on half of every neighbourhood of the origin). False with a reason.
template <typename Problem>
bool OriginHessian(const Problem& problem, const LqrResult& lqr, Eigen::MatrixXd* p,
                   std::string* error) {
  const ControlLimits<Problem::kNumControls> limits = GetControlLimits(problem);
  if (limits.type != ControlLimitType::kNone &&
      !((limits.lower.array() < 0).all() && (limits.upper.array() > 0).all())) {
    *error = "origin_constraint: value_gradient_hessian needs control limits strictly around 0";
    return false;
  }
  if (!lqr.success) {
    *error = "origin_constraint: value_gradient_hessian needs the LQR solution: " + lqr.message;
    return false;
  }
  *p = lqr.p;
  return true;
}

// Ends the minimisation once cost <= threshold (an absolute cost, 1/2 mean res^2).
class CostThreshold : public ceres::IterationCallback {
 public:
  explicit CostThreshold(double threshold) : threshold_(threshold) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& summary) override {
    return summary.cost <= threshold_ ? ceres::SOLVER_TERMINATE_SUCCESSFULLY
                                      : ceres::SOLVER_CONTINUE;
  }

 private:
  double threshold_;
};

// Ends the minimisation once the cost fell by less than tolerance (relative) over the last
// kStallSteps accepted steps (SolverOptions::stall_tolerance). Rejected steps do not count: a run
// of them is the trust region shrinking towards a step that works. Except at the fit's floor:
// there the step's predicted decrease is below the rounding of the cost itself, so the measured
// change is noise (tiny, of either sign) and larger than the prediction. A shorter step predicts
// less still, so no step from this point can be verified, and the ~15 rejections that bring the
// damping up to the Jacobian's scale (SolverOptions, min_lm_diagonal) would be idle. A rejection
// from too long a step, far from the floor, changes the cost by far more than rounding. And
// at an accepted step that changed the cost by no more than its rounding, as the model
// predicted: the refinement started at the floor.
class StallStop : public ceres::IterationCallback {
 public:
  explicit StallStop(double tolerance) : tolerance_(tolerance) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& summary) override {
    if (summary.iteration > 0 && !summary.step_is_successful) {
      if (summary.step_is_valid && summary.relative_decrease != 0) {
        const double predicted = std::abs(summary.cost_change / summary.relative_decrease);
        const double change = std::abs(summary.cost_change);
        if (predicted < change && change <= kRoundingChange * summary.cost) {
          stalled_ = true;
          return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
        }
      }
      rejected_ = true;
      return ceres::SOLVER_CONTINUE;
    }
    // An accepted step, not shortened by rejections before it, that changed the cost by at most
    // its rounding where the model predicted as little: the start was already the least-squares
    // point of these features (policy iteration often leaves it there), and the next step, a
    // factorisation as costly, could only be rejected at the floor.
    if (summary.iteration > 0 && !rejected_ && summary.step_is_valid &&
        summary.relative_decrease != 0) {
      const double before = summary.cost + summary.cost_change;
      const double predicted = std::abs(summary.cost_change / summary.relative_decrease);
      if (std::abs(summary.cost_change) <= kRoundingChange * before &&
          predicted <= kRoundingChange * before) {
        stalled_ = true;
        return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
      }
    }
    rejected_ = false;
    costs_.push_back(summary.cost);
    const size_t k = costs_.size();
    if (k > kStallSteps &&
        !(costs_[k - 1 - kStallSteps] - costs_[k - 1] > tolerance_ * costs_[k - 1 - kStallSteps])) {
      stalled_ = true;
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    }
    return ceres::SOLVER_CONTINUE;
  }
  bool stalled() const { return stalled_; }
  static constexpr size_t kStallSteps = 5;
  // A relative change of the cost this small, from a step predicted to change it less, is the
  // rounding of the cost's evaluation: the residuals carry eps times the size of their terms,
  // which at the floor are far larger than the residuals themselves.
  static constexpr double kRoundingChange = 1e-6;

 private:
  double tolerance_;
  std::vector<double> costs_;
  bool stalled_ = false;
  bool rejected_ = false;  // the last step was rejected
};

// The cost below which the refinement stops: rms(res) <= tol rms(r)  <=>
// 1/2 mean(res^2) <= 1/2 tol^2 mean(r^2) (see SolverOptions::residual_tolerance).
template <int n, int m>
double CostThresholdFor(const CollocationSet<n, m>& set, double residual_tolerance) {
  double mean_r2 = 0;
  for (int i = 0; i < set.num_points(); ++i) {
    const double w = set.weight(i) / set.weight();
    mean_r2 += w * w * set.state_cost(i) * set.state_cost(i);
  }
  mean_r2 /= std::max(1, set.num_points());
  return 0.5 * residual_tolerance * residual_tolerance * mean_r2;
}

// 1/2 [(1/M) sum res^2 + lambda ||beta||^2] at the model's beta.
template <int n, int m>
double HjbCost(const CollocationSet<n, m>& set, const ValueModel& model,
               const ControlLaw<m>& law, double lambda) {
  double sum = 0;
  for (int i = 0; i < set.num_points(); ++i) {
    const HjbCostFunction<n, m> point(&set, &model, &law, i);
    const double* parameters[] = {model.beta().data()};
    double res = 0;
    if (!point.Evaluate(parameters, &res, nullptr)) return std::numeric_limits<double>::infinity();
    sum += res * res;
  }
  return 0.5 * (sum + lambda * model.beta().squaredNorm());
}


// Value data as linear rows D beta - d of the least-squares problem (ValueDataRows).
struct DataRows {
  Eigen::MatrixXd d;
  Eigen::VectorXd target;
  int rows() const { return static_cast<int>(target.size()); }
  // 1/2 ||D beta - d||^2, the rows' share of the cost.
  double Cost(const Eigen::VectorXd& beta) const {
    return rows() > 0 ? 0.5 * (d * beta - target).squaredNorm() : 0.0;
  }
};

// The policy-iteration least-squares system at the model's beta: rows 0..M-1 of *jacobian get
// the structured Jacobian, the next K the data rows if given (the rest is left for
// RegularizedLeastSquares), *rhs = J beta - res, then d.
template <int n, int m>
bool FillPolicySystem(const CollocationSet<n, m>& set, const ControlLaw<m>& law,
                      const ValueModel& model, Eigen::MatrixXd* jacobian, Eigen::VectorXd* rhs,
                      std::string* error, const DataRows* data = nullptr) {
  const int num_points = set.num_points();
  const int num_hidden = model.num_hidden();
  const int num_data = data != nullptr ? data->rows() : 0;
  jacobian->resize(num_points + num_data + num_hidden, num_hidden);
  rhs->resize(num_points + num_data);
  if (num_data > 0) {
    jacobian->middleRows(num_points, num_data) = data->d;
    rhs->tail(num_data) = data->target;
  }
  Eigen::VectorXd row(num_hidden);
  for (int i = 0; i < num_points; ++i) {
    double res = 0;
    if (!EvaluateHjbPoint(set, model, law, i, model.beta().data(), &res, row.data())) {
      *error = "policy iteration: non-finite HJB residual";
      return false;
    }
    // res = J beta + c exactly for fixed u (V is linear in beta), so c = res - J beta.
    jacobian->row(i) = row.transpose();
    (*rhs)[i] = -(res - row.dot(model.beta()));
  }
  return true;
}


// Rows D p - d of a linear least-squares block over one parameter block of D.cols() values.
class LinearResiduals final : public ceres::CostFunction {
 public:
  LinearResiduals(Eigen::MatrixXd d, Eigen::VectorXd target)
      : d_(std::move(d)), target_(std::move(target)) {
    set_num_residuals(static_cast<int>(d_.rows()));
    mutable_parameter_block_sizes()->push_back(static_cast<int>(d_.cols()));
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const Eigen::Map<const Eigen::VectorXd> p(parameters[0], d_.cols());
    Eigen::Map<Eigen::VectorXd>(residuals, d_.rows()) = d_ * p - target_;
    if (jacobians != nullptr && jacobians[0] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          jacobians[0], d_.rows(), d_.cols()) = d_;
    }
    return true;
  }

 private:
  Eigen::MatrixXd d_;
  Eigen::VectorXd target_;
};

// The rollout data's residuals weight * rms(r) * (V(x_k) - J_k) / J_k / sqrt(K), as rows
// D beta - d (V is affine in beta).
template <int n, int m>
DataRows ValueDataRows(const CollocationSet<n, m>& set, const ValueModel& model,
                       const RolloutCosts& data, double weight) {
  const int count = static_cast<int>(data.costs.size());
  double mean_r2 = 0;
  for (int i = 0; i < set.num_points(); ++i) mean_r2 += set.state_cost(i) * set.state_cost(i);
  const double scale = weight * std::sqrt(mean_r2 / std::max(1, set.num_points())) /
                       std::sqrt(static_cast<double>(std::max(1, count)));
  DataRows rows;
  rows.d.resize(count, model.num_hidden());
  rows.target.resize(count);
  Eigen::VectorXd phi(model.num_hidden());
  for (int k = 0; k < count; ++k) {
    const double* x = data.points.row(k).data();
    model.Features(x, phi.data());
    const Eigen::Map<const Eigen::Matrix<double, n, 1>> xv(x);
    const double row_scale = scale / data.costs[k];
    rows.d.row(k) = row_scale * phi.transpose();
    rows.target[k] = row_scale * (data.costs[k] - xv.dot(model.quadratic() * xv));
  }
  return rows;
}

// How much the rms HJB residual on the domain's points may grow when the training region grows:
// some growth is the price of fitting the states outside, but a fit that fails on the domain
// cannot give V there, however the boundary's closed loop looks.
constexpr double kRegionResidualGrowth = 10.0;
// Step 3 is skipped when the rms HJB residual on the domain is at most this share of the rms
// running cost: V is then as good as the rollouts' RK4 costs could make it.
constexpr double kRolloutSkip = 1e-8;
}  // namespace internal
}  // namespace xtfc

#endif  // XTFC_INTERNAL_SOLVER_INTERNAL_H_
