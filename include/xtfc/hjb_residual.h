// The HJB residual at one collocation point, as a Ceres residual block on beta.
//
// With p = B(x)^T Vx and u* = argmin_u p . u + g(u) (control.h), the stationary HJB residual
// (paper, eqs. 8 and 19) is
//
//   res(x) = Vx^T (A(x) + B(x) u*) + r(x) + g(u*),       Vx = grad V(x; beta) = W^T (d(x) .* beta).
//
// Every point's residual is scaled by 1/sqrt(M) so that the Ceres cost 1/2 sum res^2 is half the
// paper's mean-square loss (eq. 20), independent of the number of points M; with
// ResidualWeighting::kRelative also by the running cost's scale at the point (see there).
//
// Two cost functions with one templated core (HjbResidual):
//  - HjbAutoDiffFunctor, wrapped by ceres::DynamicAutoDiffCostFunction (the design card's path):
//    Vx by forward-mode Jets through the activation, beta by Ceres' Jets. O(N^2 n) per point.
//  - HjbCostFunction, the structured Jacobian: V is linear in beta and u* minimises the
//    Hamiltonian, so by the envelope theorem d res / d beta = Phi_x(x) (A(x) + B(x) u*), i.e.
//    d_j(x) w_j . f(x). O(N n) per point and no allocation in Evaluate.
// Both return false on a non-finite residual. Per-point data (A, B, r and d) are computed once in
// a CollocationSet shared by all blocks.

#ifndef XTFC_HJB_RESIDUAL_H_
#define XTFC_HJB_RESIDUAL_H_

#include <cmath>
#include <vector>

#include "Eigen/Core"
#include "ceres/cost_function.h"
#include "ceres/dynamic_autodiff_cost_function.h"
#include "ceres/jet.h"
#include "glog/logging.h"
#include "xtfc/control.h"
#include "xtfc/sampling.h"
#include "xtfc/value_model.h"

namespace xtfc {

enum class JacobianType {
  kStructured,  // HjbCostFunction
  kAutoDiff,    // ceres::DynamicAutoDiffCostFunction<HjbAutoDiffFunctor>
};

// "structured" or "autodiff" (case-insensitive).
bool StringToJacobianType(std::string value, JacobianType* type);
const char* JacobianTypeToString(JacobianType type);

// The weight of each collocation point's residual.
enum class ResidualWeighting {
  kUniform,   // 1/sqrt(M) everywhere: the paper's mean-square loss
  // Also rbar / (r(x_i) + 0.01 rbar), rbar the mean of r over the points: the residual relative
  // to the running cost. V(x0) - J(x0) is the residual integrated along the closed loop, and a
  // slowly decaying loop spends most of its time near the origin, where r and so the residual
  // are small and uniform weights all but ignore them. The 1% floor keeps the origin's own
  // points (r = 0) finite.
  kRelative,
};

// "uniform" or "relative" (case-insensitive).
bool StringToResidualWeighting(std::string value, ResidualWeighting* weighting);
const char* ResidualWeightingToString(ResidualWeighting weighting);

// The residual from Vx. a: A(x), n values; b: B(x) row-major; u: the minimising control (out).
template <typename T, int kNumStates, int kNumControls>
T HjbResidual(const ControlLaw<kNumControls>& law, const double* a, const double* b, double r,
              const T* vx, T* u) {
  T p[kNumControls];
  for (int k = 0; k < kNumControls; ++k) {
    p[k] = T(0.0);
    for (int i = 0; i < kNumStates; ++i) p[k] += b[i * kNumControls + k] * vx[i];
  }
  law.Minimize(p, u);
  T res = T(r) + law.Cost(u);
  for (int i = 0; i < kNumStates; ++i) res += vx[i] * a[i];
  for (int k = 0; k < kNumControls; ++k) res += p[k] * u[k];
  return res;
}

// A collocation set caches its feature slopes up to this size. They are an M x N matrix, as
// large as the Jacobian itself, which would double a large solve's memory; above it each
// evaluation recomputes them: one exp per point and neuron, small beside a step's M N^2 algebra
// (README, "Defaults that follow the dimension").
constexpr double kSlopeCacheBytes = 256e6;

// Everything about the collocation points that does not depend on beta.
template <int kNumStates, int kNumControls>
class CollocationSet {
 public:
  template <typename Problem>
  CollocationSet(const Problem& problem, const ValueModel& model, const PointMatrix& points,
                 ResidualWeighting weighting = ResidualWeighting::kUniform,
                 double slope_cache_bytes = kSlopeCacheBytes)
      : points_(points),
        drift_(points.rows(), kNumStates),
        input_(points.rows(), kNumStates * kNumControls),
        state_cost_(points.rows()),
        quadratic_gradient_(points.rows(), kNumStates),
        weights_(points.rows()),
        weight_(1.0 / std::sqrt(static_cast<double>(points.rows()))) {
    static_assert(Problem::kNumStates == kNumStates && Problem::kNumControls == kNumControls,
                  "CollocationSet dimensions differ from the problem's");
    CHECK_EQ(points.cols(), kNumStates);
    const double slope_bytes = 8.0 * static_cast<double>(points.rows()) * model.num_hidden();
    if (slope_bytes <= slope_cache_bytes) {
      slopes_.resize(points.rows(), model.num_hidden());
    } else {
      features_ = model;
    }
    for (int i = 0; i < num_points(); ++i) {
      const double* xi = x(i);
      problem.Drift(xi, drift_.row(i).data());
      problem.InputMatrix(xi, input_.row(i).data());
      state_cost_[i] = problem.StateCost(xi);
      if (slopes_.rows() > 0) model.FeatureSlopes(xi, slopes_.row(i).data());
      model.QuadraticGradient(xi, quadratic_gradient_.row(i).data());
    }
    weights_.setConstant(weight_);
    if (weighting == ResidualWeighting::kRelative && num_points() > 0) {
      const double floor = 0.01 * state_cost_.mean();
      if (floor > 0) {
        weights_ = weight_ * (100 * floor) / (state_cost_.array() + floor);
      }
    }
  }

  int num_points() const { return static_cast<int>(points_.rows()); }
  const PointMatrix& points() const { return points_; }
  const double* x(int i) const { return points_.row(i).data(); }
  const double* drift(int i) const { return drift_.row(i).data(); }
  const double* input(int i) const { return input_.row(i).data(); }
  double state_cost(int i) const { return state_cost_[i]; }
  // d_j(x_i), j < N: the cached row, or computed into scratch (N values) where the cache would
  // exceed kSlopeCacheBytes.
  const double* slopes(int i, double* scratch) const {
    if (slopes_.rows() > 0) return slopes_.row(i).data();
    features_.FeatureSlopes(x(i), scratch);
    return scratch;
  }
  bool slopes_cached() const { return slopes_.rows() > 0; }
  // 2 P x_i: the model's fixed quadratic part's gradient (value_model.h).
  const double* quadratic_gradient(int i) const { return quadratic_gradient_.row(i).data(); }
  // 1 / sqrt(M), and point i's weight (that times its ResidualWeighting factor).
  double weight() const { return weight_; }
  double weight(int i) const { return weights_[i]; }

 private:
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  PointMatrix points_;
  RowMajor drift_;
  RowMajor input_;
  Eigen::VectorXd state_cost_;
  ValueModel features_;  // where the slopes are not cached: the model's w and b (beta unused)
  RowMajor slopes_;  // M x N: d_j(x_i), or empty
  RowMajor quadratic_gradient_;  // M x n
  Eigen::VectorXd weights_;
  double weight_;
};

// One point, autodiff. Holds pointers: the set, model and law outlive the ceres::Problem.
template <int kNumStates, int kNumControls>
class HjbAutoDiffFunctor {
 public:
  HjbAutoDiffFunctor(const CollocationSet<kNumStates, kNumControls>* set, const ValueModel* model,
                     const ControlLaw<kNumControls>* law, int index)
      : set_(set), model_(model), law_(law), index_(index) {}

  template <typename T>
  bool operator()(T const* const* parameters, T* residual) const {
    T vx[kNumStates];
    model_->GradientByAutoDiff<kNumStates>(set_->x(index_), parameters[0], vx);
    T u[kNumControls];
    const T res = HjbResidual<T, kNumStates, kNumControls>(
        *law_, set_->drift(index_), set_->input(index_), set_->state_cost(index_), vx, u);
    residual[0] = set_->weight(index_) * res;
    using std::isfinite;
    return isfinite(residual[0]);
  }

 private:
  const CollocationSet<kNumStates, kNumControls>* set_;
  const ValueModel* model_;
  const ControlLaw<kNumControls>* law_;
  int index_;
};

// Jets of 32 derivatives: DynamicAutoDiffCostFunction calls the functor ceil(N / stride) times,
// each pass re-evaluating all N activations on Jets in x, so a wide stride cuts that fixed cost;
// past ~32 the Jet arithmetic per neuron dominates and wider Jets stop paying (README, "Where
// the time goes").
constexpr int kAutoDiffStride = 32;

template <int kNumStates, int kNumControls>
ceres::CostFunction* MakeAutoDiffHjbCost(const CollocationSet<kNumStates, kNumControls>* set,
                                         const ValueModel* model,
                                         const ControlLaw<kNumControls>* law, int index) {
  using Functor = HjbAutoDiffFunctor<kNumStates, kNumControls>;
  auto* cost = new ceres::DynamicAutoDiffCostFunction<Functor, kAutoDiffStride>(
      new Functor(set, model, law, index));
  cost->AddParameterBlock(model->num_hidden());
  cost->SetNumResiduals(1);
  return cost;
}

// Point i's weighted residual at beta and, if jacobian is not null, its structured Jacobian row
// (N values): weight d_j(x_i) w_j . f(x_i, u*). False on a non-finite residual. No allocation
// (but a thread's first uncached call, which sizes its scratch row).
template <int kNumStates, int kNumControls>
bool EvaluateHjbPoint(const CollocationSet<kNumStates, kNumControls>& set, const ValueModel& model,
                      const ControlLaw<kNumControls>& law, int i, const double* beta_values,
                      double* residual, double* jacobian) {
  const int num_hidden = model.num_hidden();
  const Eigen::Map<const Eigen::ArrayXd> beta(beta_values, num_hidden);
  double* scratch = nullptr;
  if (!set.slopes_cached()) {
    static thread_local std::vector<double> row;
    if (static_cast<int>(row.size()) < num_hidden) row.resize(num_hidden);
    scratch = row.data();
  }
  const Eigen::Map<const Eigen::ArrayXd> d(set.slopes(i, scratch), num_hidden);
  const Eigen::MatrixXd& w = model.weights();
  double vx[kNumStates];
  const double* offset = set.quadratic_gradient(i);
  for (int k = 0; k < kNumStates; ++k) vx[k] = offset[k] + (w.col(k).array() * d * beta).sum();
  double u[kNumControls];
  const double* a = set.drift(i);
  const double* b = set.input(i);
  const double res =
      HjbResidual<double, kNumStates, kNumControls>(law, a, b, set.state_cost(i), vx, u);
  if (!std::isfinite(res)) return false;
  const double weight = set.weight(i);
  *residual = weight * res;
  if (jacobian != nullptr) {
    Eigen::Matrix<double, kNumStates, 1> f;
    for (int k = 0; k < kNumStates; ++k) {
      f[k] = a[k];
      for (int c = 0; c < kNumControls; ++c) f[k] += b[k * kNumControls + c] * u[c];
    }
    Eigen::Map<Eigen::VectorXd> row(jacobian, num_hidden);
    row.noalias() = w * f;
    row.array() *= weight * d;
  }
  return true;
}

// One point, structured Jacobian.
template <int kNumStates, int kNumControls>
class HjbCostFunction final : public ceres::CostFunction {
 public:
  HjbCostFunction(const CollocationSet<kNumStates, kNumControls>* set, const ValueModel* model,
                  const ControlLaw<kNumControls>* law, int index)
      : set_(set), model_(model), law_(law), index_(index) {
    set_num_residuals(1);
    mutable_parameter_block_sizes()->push_back(model->num_hidden());
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    double* jacobian = jacobians != nullptr ? jacobians[0] : nullptr;
    return EvaluateHjbPoint(*set_, *model_, *law_, index_, parameters[0], residuals, jacobian);
  }

 private:
  const CollocationSet<kNumStates, kNumControls>* set_;
  const ValueModel* model_;
  const ControlLaw<kNumControls>* law_;
  int index_;
};

template <int kNumStates, int kNumControls>
ceres::CostFunction* MakeHjbCost(JacobianType type,
                                 const CollocationSet<kNumStates, kNumControls>* set,
                                 const ValueModel* model, const ControlLaw<kNumControls>* law,
                                 int index) {
  if (type == JacobianType::kAutoDiff) return MakeAutoDiffHjbCost(set, model, law, index);
  return new HjbCostFunction<kNumStates, kNumControls>(set, model, law, index);
}

}  // namespace xtfc

#endif  // XTFC_HJB_RESIDUAL_H_
