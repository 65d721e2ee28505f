// The spline basis' solve (ValueModelOptions::basis = kSpline): Step 2 on a sparse problem.
//
// Every coefficient is its own Ceres parameter block and every collocation point a residual
// block over the 4^n coefficients of its cell and the 4^n of the origin's (the constrained
// expression's Taylor terms), so Ceres' sparse normal Cholesky (SuiteSparse) takes each
// Levenberg-Marquardt step. The warm start needs no fit: with beta = 0 the model is the LQR
// value x^T P x, which origin_constraint value_gradient_hessian fixes. Not a public header:
// SolveOnPoints calls it.

#ifndef XTFC_INTERNAL_SPLINE_REFINEMENT_H_
#define XTFC_INTERNAL_SPLINE_REFINEMENT_H_

#include <algorithm>
#include <cmath>
#include <memory>
#include <iomanip>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "ceres/cost_function.h"
#include "ceres/dynamic_autodiff_cost_function.h"
#include "ceres/problem.h"
#include "ceres/solver.h"
#include "ceres/types.h"
#include "ceres/sized_cost_function.h"
#include "xtfc/control.h"
#include "xtfc/hjb_residual.h"
#include "xtfc/sampling.h"
#include "xtfc/spline_grid.h"
#include "xtfc/value_model.h"

namespace xtfc {
namespace internal {

// Why a problem of n states cannot take the spline basis (n > kMaxSplineStates).
inline std::string TooManySplineStates(int n) {
  return "spline takes at most " + std::to_string(kMaxSplineStates) + " states; this problem has " +
         std::to_string(n);
}

// Dogleg needs a factorisation: with an iterative linear solver the spline keeps LM.
inline bool IsIterative(ceres::LinearSolverType type) {
  return type == ceres::CGNR || type == ceres::ITERATIVE_SCHUR;
}

// One collocation point's fixed data: A(x), B(x), r(x), its weight, 2 P x and its features'
// gradients (n per coefficient, ValueModel::SparseFeatures).
template <int n, int m>
struct SplinePoint {
  double drift[n];
  double input[n * m];
  double state_cost = 0;
  double weight = 0;
  double quadratic_gradient[n];
  std::vector<int> indices;
  std::vector<double> gradients;
};

// The residual from the coefficients' values: Vx = 2 P x + sum_k c_k dphi_k/dx.
template <int n, int m, typename T>
T SplineHjbResidual(const SplinePoint<n, m>& point, const ControlLaw<m>& law,
                    const T* coefficients, T* u) {
  T vx[n];
  for (int i = 0; i < n; ++i) vx[i] = T(point.quadratic_gradient[i]);
  const int count = static_cast<int>(point.indices.size());
  for (int k = 0; k < count; ++k) {
    for (int i = 0; i < n; ++i) vx[i] += coefficients[k] * point.gradients[k * n + i];
  }
  return point.weight * HjbResidual<T, n, m>(law, point.drift, point.input, point.state_cost, vx,
                                              u);
}

// The design card's path: Jets through the control law and the HJB residual.
template <int n, int m>
class SplineHjbFunctor {
 public:
  SplineHjbFunctor(const SplinePoint<n, m>* point, const ControlLaw<m>* law)
      : point_(point), law_(law) {}
  template <typename T>
  bool operator()(T const* const* parameters, T* residual) const {
    const int count = static_cast<int>(point_->indices.size());
    T coefficients[2 * (1 << (2 * n))];
    for (int k = 0; k < count; ++k) coefficients[k] = parameters[k][0];
    T u[m];
    residual[0] = SplineHjbResidual(*point_, *law_, coefficients, u);
    using std::isfinite;
    return isfinite(residual[0]);
  }

 private:
  const SplinePoint<n, m>* point_;
  const ControlLaw<m>* law_;
};

// The same residual with the Jacobian in closed form: the minimised Hamiltonian's derivative in
// Vx is the closed loop's velocity A + B u* (the envelope theorem; u* is a minimiser for every
// control cost xtfc has), so d res / d c_k = weight * (A + B u*) . dphi_k/dx.
template <int n, int m>
class SplineHjbCostFunction final : public ceres::CostFunction {
 public:
  SplineHjbCostFunction(const SplinePoint<n, m>* point, const ControlLaw<m>* law)
      : point_(point), law_(law) {
    set_num_residuals(1);
    mutable_parameter_block_sizes()->assign(point->indices.size(), 1);
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const int count = static_cast<int>(point_->indices.size());
    double coefficients[2 * (1 << (2 * n))];
    for (int k = 0; k < count; ++k) coefficients[k] = parameters[k][0];
    double u[m];
    residuals[0] = SplineHjbResidual(*point_, *law_, coefficients, u);
    if (!std::isfinite(residuals[0])) return false;
    if (jacobians == nullptr) return true;
    double velocity[n];
    for (int i = 0; i < n; ++i) {
      velocity[i] = point_->drift[i];
      for (int k = 0; k < m; ++k) velocity[i] += point_->input[i * m + k] * u[k];
    }
    for (int k = 0; k < count; ++k) {
      if (jacobians[k] == nullptr) continue;
      double d = 0;
      for (int i = 0; i < n; ++i) d += velocity[i] * point_->gradients[k * n + i];
      jacobians[k][0] = point_->weight * d;
    }
    return true;
  }

 private:
  const SplinePoint<n, m>* point_;
  const ControlLaw<m>* law_;
};

// phi(x) . c - target at one point: the spline's V fitted to given values (ProjectValue).
class SplineValueResidual final : public ceres::CostFunction {
 public:
  SplineValueResidual(std::vector<double> values, double target)
      : values_(std::move(values)), target_(target) {
    set_num_residuals(1);
    mutable_parameter_block_sizes()->assign(values_.size(), 1);
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    residuals[0] = -target_;
    for (size_t k = 0; k < values_.size(); ++k) {
      residuals[0] += values_[k] * parameters[k][0];
      if (jacobians != nullptr && jacobians[k] != nullptr) jacobians[k][0] = values_[k];
    }
    return true;
  }

 private:
  std::vector<double> values_;
  double target_;
};

// Sets *model's coefficients (its grid and quadratic part kept) to the least-squares fit of
// source's V at points: the start of a solve on a grown grid from the last one's V, which is far
// closer than the LQR value where the limits act. A linear problem: one Gauss-Newton step, by
// Ceres' sparse normal Cholesky.
inline bool ProjectValue(const ValueModel& source, const PointMatrix& points, int num_threads,
                         ValueModel* model, std::string* error) {
  ceres::Problem problem;
  double* beta = model->mutable_beta()->data();
  std::vector<int> indices;
  std::vector<double> values, gradients;
  std::vector<double*> blocks;
  for (int p = 0; p < points.rows(); ++p) {
    const double* x = points.row(p).data();
    model->SparseFeatures(x, &indices, &values, &gradients);
    const Eigen::Map<const Eigen::VectorXd> state(x, points.cols());
    const double target = source.Value(x) - state.dot(model->quadratic() * state);
    if (!std::isfinite(target)) {
      *error = "the initial model's V is not finite at a collocation point";
      return false;
    }
    blocks.clear();
    for (int index : indices) blocks.push_back(beta + index);
    problem.AddResidualBlock(new SplineValueResidual(values, target), nullptr, blocks);
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  options.max_num_iterations = 2;
  options.num_threads = num_threads;
  options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  if (!summary.IsSolutionUsable() || !model->beta().allFinite()) {
    *error = "projecting the initial model onto the spline grid: " + summary.message;
    return false;
  }
  return true;
}

// sqrt(lambda) c_k: one coefficient's share of the paper's lambda ||beta||^2.
class CoefficientPrior final : public ceres::SizedCostFunction<1, 1> {
 public:
  explicit CoefficientPrior(double scale) : scale_(scale) {}
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    residuals[0] = scale_ * parameters[0][0];
    if (jacobians != nullptr && jacobians[0] != nullptr) jacobians[0][0] = scale_;
    return true;
  }

 private:
  double scale_;
};

// The grid over the box [lower, upper] holding the training points, cells of spacing * scale.
// False, with the reason, when it would exceed kMaxSplineCoefficients.
inline bool SplineGridFor(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                          const Eigen::VectorXd& scale, double spacing, SplineGrid* grid,
                          std::string* error) {
  const Eigen::VectorXi cells = SplineGrid::CellsFor(lower, upper, scale, spacing);
  const double count = SplineGrid::CountCoefficients(cells);
  if (!(count <= kMaxSplineCoefficients)) {
    std::ostringstream why;
    why << std::setprecision(12) << "spline_spacing: the grid over the training box would have "
        << count << " coefficients (at most " << kMaxSplineCoefficients
        << "); raise the spacing";
    *error = why.str();
    return false;
  }
  *grid = SplineGrid(lower, upper, cells);
  return true;
}

// Each cell's share of points: points_per_cell of one low-discrepancy sequence (sampling, seed),
// point k in cell k / points_per_cell, so that every coefficient is pinned by the points of the
// 4^n cells it spans.
inline PointMatrix SplineCellPoints(const SplineGrid& grid, int points_per_cell,
                                    Sampling sampling, uint64_t seed) {
  const int n = grid.num_states();
  int num_cells = 1;
  for (int i = 0; i < n; ++i) num_cells *= grid.cells()[i];
  const int count = num_cells * points_per_cell;
  const PointMatrix unit = SamplePoints(sampling, Eigen::VectorXd::Zero(n),
                                        Eigen::VectorXd::Ones(n), count, seed);
  PointMatrix points(unit.rows(), n);
  for (int p = 0; p < unit.rows(); ++p) {
    int cell = std::min(p / points_per_cell, num_cells - 1);
    for (int i = n - 1; i >= 0; --i) {
      const int c = cell % grid.cells()[i];
      cell /= grid.cells()[i];
      points(p, i) = grid.lower()[i] + (c + unit(p, i)) * grid.width(i);
    }
  }
  return points;
}

}  // namespace internal
}  // namespace xtfc

#endif  // XTFC_INTERNAL_SPLINE_REFINEMENT_H_
