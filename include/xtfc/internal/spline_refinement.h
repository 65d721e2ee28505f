// The spline basis' solve (ValueModelOptions::basis = kSpline): Step 2 on a sparse problem.
//
// The origin constraint ties the 4^n coefficients of the splines that do not vanish at the origin
// together: on the null space of their Taylor functionals (value, gradient and Hessian at 0),
// T2[S] = 0 and V = x^T P x + S, so a collocation point's residual depends on its own cell's 4^n
// coefficients alone. Those 4^n form one Ceres parameter block on that null space
// (SplineOriginManifold); every other coefficient is in a run along the last axis
// (SplineBlocks), and each point is a residual block over the few blocks its cell touches. Ceres'
// sparse normal Cholesky (SuiteSparse) takes each step; its set-up is per pair of a residual's
// blocks, so fewer, larger blocks make it cheaper. The warm start needs no fit: with beta = 0 the
// model is the LQR value x^T P x, which origin_constraint value_gradient_hessian fixes. Not a
// public header: SolveOnPoints calls it.

#ifndef XTFC_INTERNAL_SPLINE_REFINEMENT_H_
#define XTFC_INTERNAL_SPLINE_REFINEMENT_H_

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <iomanip>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "Eigen/QR"
#include "ceres/cost_function.h"
#include "ceres/dynamic_autodiff_cost_function.h"
#include "ceres/manifold.h"
#include "ceres/ordered_groups.h"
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

// Coefficients per block along the last axis, away from the origin's block.
constexpr int kSplineRun = 4;
// A solve on a grown grid starts from the LQR value rather than the last V's fit where that
// costs less than this share of the fit's HJB cost (SolveSplineOnPoints).
constexpr double kLqrStartShare = 0.1;

// The solve's parameter blocks over a grid's coefficients, and their storage: each block is
// contiguous in a vector of "places" (ToPlaces, FromPlaces), block 0 the origin's.
struct SplineBlocks {
  std::vector<int> place;   // coefficient -> its place
  std::vector<int> block;   // coefficient -> its block
  std::vector<int> start;   // block -> its first place
  std::vector<int> size;    // block -> its number of coefficients
  std::vector<int> origin;  // block 0's coefficients, in place order
  // The origin's Taylor functionals on block 0: value, gradient and the Hessian's upper triangle
  // at x = 0, one row each; and an orthonormal basis of their null space.
  Eigen::MatrixXd constraint;
  Eigen::MatrixXd null_space;
};

inline SplineBlocks MakeSplineBlocks(const SplineGrid& grid, int run) {
  const int n = grid.num_states();
  SplineBlocks layout;
  std::vector<double> rows;
  const int num_rows = 1 + n + n * (n + 1) / 2;
  const double zero[kMaxSplineStates] = {};
  grid.ForEachLocalWithHessian(zero, [&](int index, double value, const double* gradient,
                                         const double* hessian) {
    layout.origin.push_back(index);
    rows.push_back(value);
    rows.insert(rows.end(), gradient, gradient + n);
    for (int i = 0; i < n; ++i) {
      for (int k = i; k < n; ++k) rows.push_back(hessian[i * n + k]);
    }
  });
  const int num_origin = static_cast<int>(layout.origin.size());
  layout.constraint = Eigen::Map<const Eigen::MatrixXd>(rows.data(), num_rows, num_origin);
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(layout.constraint.transpose());
  const Eigen::MatrixXd q = qr.householderQ();
  layout.null_space = q.rightCols(num_origin - qr.rank());

  const int count = grid.num_coefficients();
  layout.place.assign(count, -1);
  layout.block.assign(count, -1);
  layout.start.push_back(0);
  layout.size.push_back(num_origin);
  for (int k = 0; k < num_origin; ++k) {
    layout.place[layout.origin[k]] = k;
    layout.block[layout.origin[k]] = 0;
  }
  // Runs aligned with the origin's first coefficient along the last axis, so that the origin's
  // lines are cut into whole runs.
  const int along_last = grid.cells()[n - 1] + 3;
  const int phase = (layout.origin[0] % along_last) % run;
  int next = num_origin;
  int64_t previous = -1;
  for (int c = 0; c < count; ++c) {
    if (layout.block[c] == 0) {
      previous = -1;
      continue;
    }
    const int64_t key = static_cast<int64_t>(c / along_last) * (along_last + 1) +
                        (c % along_last + run - phase) / run;
    if (key != previous) {
      layout.start.push_back(next);
      layout.size.push_back(0);
      previous = key;
    }
    layout.block[c] = static_cast<int>(layout.start.size()) - 1;
    layout.place[c] = next++;
    ++layout.size.back();
  }
  return layout;
}

// Ceres' groups for an elimination order by nested dissection of the blocks' grid: each box is
// cut across its longest axis by a slab of the blocks within three coefficients of its middle,
// which no spline couples across; the two halves are cut again, down to boxes of a few blocks,
// which are group 0, and each slab's group is eliminated after those of the halves it divides.
// CAMD orders within the groups. On a grid of three or more axes this fills the Cholesky factor
// far less than Ceres' own AMD ordering.
inline std::vector<int> DissectionGroups(const SplineGrid& grid, const SplineBlocks& layout) {
  const int n = grid.num_states();
  const int num_blocks = static_cast<int>(layout.start.size());
  // Each block's extent along each axis, in coefficient indices.
  std::vector<int> low(num_blocks * n, std::numeric_limits<int>::max());
  std::vector<int> high(num_blocks * n, -1);
  for (int c = 0; c < grid.num_coefficients(); ++c) {
    const int b = layout.block[c];
    int rest = c;
    for (int i = n - 1; i >= 0; --i) {
      const int k = rest % (grid.cells()[i] + 3);
      rest /= grid.cells()[i] + 3;
      low[b * n + i] = std::min(low[b * n + i], k);
      high[b * n + i] = std::max(high[b * n + i], k);
    }
  }
  constexpr int kLeafBlocks = 64;
  constexpr int kTop = 1000;
  std::vector<int> group(num_blocks, 0);
  std::vector<int> all(num_blocks);
  for (int b = 0; b < num_blocks; ++b) all[b] = b;
  std::function<void(const std::vector<int>&, int)> cut = [&](const std::vector<int>& blocks,
                                                                int depth) {
    if (static_cast<int>(blocks.size()) <= kLeafBlocks) return;
    int axis = 0, from = 0, to = 0;
    for (int i = 0; i < n; ++i) {
      int a = std::numeric_limits<int>::max(), z = -1;
      for (int b : blocks) {
        a = std::min(a, low[b * n + i]);
        z = std::max(z, high[b * n + i]);
      }
      if (z - a > to - from) {
        axis = i;
        from = a;
        to = z;
      }
    }
    const int middle = (from + to) / 2 - 1;
    std::vector<int> left, right;
    for (int b : blocks) {
      if (high[b * n + axis] < middle) {
        left.push_back(b);
      } else if (low[b * n + axis] > middle + 2) {
        right.push_back(b);
      } else {
        group[b] = kTop - depth;
      }
    }
    if (left.empty() || right.empty()) {
      for (int b : blocks) group[b] = 0;
      return;
    }
    cut(left, depth + 1);
    cut(right, depth + 1);
  };
  cut(all, 0);
  return group;
}

// Sets options' linear_solver_ordering to DissectionGroups' over the blocks problem holds, unless
// the options have an ordering already or factor no sparse normal equations.
inline void UseDissectionOrdering(const SplineGrid& grid, const SplineBlocks& layout,
                                  double* places, const ceres::Problem& problem,
                                  ceres::Solver::Options* options) {
  if (options->linear_solver_type != ceres::SPARSE_NORMAL_CHOLESKY ||
      options->linear_solver_ordering != nullptr) {
    return;
  }
  const std::vector<int> groups = DissectionGroups(grid, layout);
  auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
  for (size_t b = 0; b < groups.size(); ++b) {
    double* block = places + layout.start[b];
    if (problem.HasParameterBlock(block)) ordering->AddElementToGroup(block, groups[b]);
  }
  options->linear_solver_ordering = std::move(ordering);
}

inline std::vector<double> ToPlaces(const SplineBlocks& layout, const Eigen::VectorXd& beta) {
  std::vector<double> places(beta.size());
  for (int c = 0; c < beta.size(); ++c) places[layout.place[c]] = beta[c];
  return places;
}

inline void FromPlaces(const SplineBlocks& layout, const std::vector<double>& places,
                       Eigen::VectorXd* beta) {
  for (int c = 0; c < beta->size(); ++c) (*beta)[c] = places[layout.place[c]];
}

// Whether beta's origin coefficients are on the constraint's null space (to rounding).
inline bool OnOriginNullSpace(const SplineBlocks& layout, const Eigen::VectorXd& beta) {
  Eigen::VectorXd b(layout.origin.size());
  for (size_t k = 0; k < layout.origin.size(); ++k) b[k] = beta[layout.origin[k]];
  return (layout.constraint * b).norm() <= 1e-12 * layout.constraint.norm() * b.norm();
}

// Block 0 moves on the null space of the origin's Taylor functionals: x + N delta, N orthonormal.
class SplineOriginManifold final : public ceres::Manifold {
 public:
  explicit SplineOriginManifold(Eigen::MatrixXd basis) : basis_(std::move(basis)) {}
  int AmbientSize() const override { return static_cast<int>(basis_.rows()); }
  int TangentSize() const override { return static_cast<int>(basis_.cols()); }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    Eigen::Map<Eigen::VectorXd>(x_plus_delta, AmbientSize()) =
        Eigen::Map<const Eigen::VectorXd>(x, AmbientSize()) +
        basis_ * Eigen::Map<const Eigen::VectorXd>(delta, TangentSize());
    return true;
  }
  bool PlusJacobian(const double* /*x*/, double* jacobian) const override {
    Eigen::Map<RowMajor>(jacobian, AmbientSize(), TangentSize()) = basis_;
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    Eigen::Map<Eigen::VectorXd>(y_minus_x, TangentSize()) =
        basis_.transpose() * (Eigen::Map<const Eigen::VectorXd>(y, AmbientSize()) -
                              Eigen::Map<const Eigen::VectorXd>(x, AmbientSize()));
    return true;
  }
  bool MinusJacobian(const double* /*x*/, double* jacobian) const override {
    Eigen::Map<RowMajor>(jacobian, TangentSize(), AmbientSize()) = basis_.transpose();
    return true;
  }

 private:
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::MatrixXd basis_;
};

// A point's 4^n coefficients in the solve's blocks: the blocks it touches and, per coefficient,
// that block's slot among them and the coefficient's offset in it.
struct SplineRow {
  std::vector<int> blocks;
  std::vector<int> slot;
  std::vector<int> offset;

  void Locate(const SplineBlocks& layout, const std::vector<int>& indices) {
    blocks.clear();
    slot.clear();
    offset.clear();
    for (int index : indices) {
      const int b = layout.block[index];
      const auto found = std::find(blocks.begin(), blocks.end(), b);
      slot.push_back(static_cast<int>(found - blocks.begin()));
      if (found == blocks.end()) blocks.push_back(b);
      offset.push_back(layout.place[index] - layout.start[b]);
    }
  }
  // The blocks' sizes, for a cost function's parameter_block_sizes.
  std::vector<int32_t> Sizes(const SplineBlocks& layout) const {
    std::vector<int32_t> sizes;
    for (int b : blocks) sizes.push_back(layout.size[b]);
    return sizes;
  }
  // The blocks' storage in places.
  std::vector<double*> Pointers(const SplineBlocks& layout, double* places) const {
    std::vector<double*> pointers;
    for (int b : blocks) pointers.push_back(places + layout.start[b]);
    return pointers;
  }
  // Zeroes the Jacobian blocks Ceres asks for; true unless it asks for none.
  bool ClearJacobians(const SplineBlocks* layout, double** jacobians) const {
    if (jacobians == nullptr) return false;
    for (size_t j = 0; j < blocks.size(); ++j) {
      if (jacobians[j] != nullptr) {
        std::fill(jacobians[j], jacobians[j] + layout->size[blocks[j]], 0.0);
      }
    }
    return true;
  }
};

// One collocation point's fixed data: A(x), B(x), r(x), its weight, 2 P x, its coefficients'
// places and their splines' gradients (n per coefficient).
template <int n, int m>
struct SplinePoint {
  double drift[n];
  double input[n * m];
  double state_cost = 0;
  double weight = 0;
  double quadratic_gradient[n];
  SplineRow row;
  std::vector<double> gradients;
};

// The residual from the coefficients' values: Vx = 2 P x + sum_k c_k dphi_k/dx.
template <int n, int m, typename T>
T SplineHjbResidual(const SplinePoint<n, m>& point, const ControlLaw<m>& law,
                    const T* coefficients, T* u) {
  T vx[n];
  for (int i = 0; i < n; ++i) vx[i] = T(point.quadratic_gradient[i]);
  const int count = static_cast<int>(point.row.slot.size());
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
    const SplineRow& row = point_->row;
    T coefficients[1 << (2 * n)];
    for (size_t k = 0; k < row.slot.size(); ++k) {
      coefficients[k] = parameters[row.slot[k]][row.offset[k]];
    }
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
  SplineHjbCostFunction(const SplinePoint<n, m>* point, const ControlLaw<m>* law,
                        const SplineBlocks* layout)
      : point_(point), law_(law), layout_(layout) {
    set_num_residuals(1);
    *mutable_parameter_block_sizes() = point->row.Sizes(*layout);
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const SplineRow& row = point_->row;
    const int count = static_cast<int>(row.slot.size());
    double coefficients[1 << (2 * n)];
    for (int k = 0; k < count; ++k) coefficients[k] = parameters[row.slot[k]][row.offset[k]];
    double u[m];
    residuals[0] = SplineHjbResidual(*point_, *law_, coefficients, u);
    if (!std::isfinite(residuals[0])) return false;
    if (!row.ClearJacobians(layout_, jacobians)) return true;
    double velocity[n];
    for (int i = 0; i < n; ++i) {
      velocity[i] = point_->drift[i];
      for (int k = 0; k < m; ++k) velocity[i] += point_->input[i * m + k] * u[k];
    }
    for (int k = 0; k < count; ++k) {
      double* jacobian = jacobians[row.slot[k]];
      if (jacobian == nullptr) continue;
      double d = 0;
      for (int i = 0; i < n; ++i) d += velocity[i] * point_->gradients[k * n + i];
      jacobian[row.offset[k]] = point_->weight * d;
    }
    return true;
  }

 private:
  const SplinePoint<n, m>* point_;
  const ControlLaw<m>* law_;
  const SplineBlocks* layout_;
};

// phi(x) . c - target at one point: the spline's V fitted to given values (ProjectValue).
class SplineValueResidual final : public ceres::CostFunction {
 public:
  SplineValueResidual(SplineRow row, std::vector<double> values, double target,
                      const SplineBlocks* layout)
      : row_(std::move(row)), values_(std::move(values)), target_(target), layout_(layout) {
    set_num_residuals(1);
    *mutable_parameter_block_sizes() = row_.Sizes(*layout);
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const bool jacobian = row_.ClearJacobians(layout_, jacobians);
    residuals[0] = -target_;
    for (size_t k = 0; k < values_.size(); ++k) {
      residuals[0] += values_[k] * parameters[row_.slot[k]][row_.offset[k]];
      if (jacobian && jacobians[row_.slot[k]] != nullptr) {
        jacobians[row_.slot[k]][row_.offset[k]] = values_[k];
      }
    }
    return true;
  }

 private:
  SplineRow row_;
  std::vector<double> values_;
  double target_;
  const SplineBlocks* layout_;
};

// Puts block 0, where the problem has it, on the origin constraint's null space.
inline void SetOriginManifold(const SplineBlocks& layout, double* places,
                              ceres::Problem* problem) {
  if (problem->HasParameterBlock(places)) {
    problem->SetManifold(places, new SplineOriginManifold(layout.null_space));
  }
}

// Sets *model's coefficients (its grid and quadratic part kept) to the least-squares fit of
// source's V at points, on the origin constraint's null space: the start of a solve on a grown
// grid from the last one's V, which where the limits act is usually closer than the LQR value.
// Unless extrapolate, a spline source is taken inside its own grid only, where it was trained,
// and the LQR value beyond it: there its boundary cells' cubics carry on, which near the grid is
// a fair guess and far from it can grow without bound. A linear problem, by Ceres' sparse
// normal Cholesky: two Levenberg-Marquardt steps, damped unless exact (from Ceres' default
// radius), so that coefficients few points pin stay near zero, the LQR value; exact, the first
// step is the least-squares solution.
inline bool ProjectValue(const ValueModel& source, const PointMatrix& points,
                         const SplineBlocks& layout, bool extrapolate, bool exact,
                         int num_threads, ValueModel* model, std::string* error) {
  std::vector<double> places(model->num_hidden(), 0.0);
  ceres::Problem problem;
  std::vector<int> indices;
  std::vector<double> values;
  for (int p = 0; p < points.rows(); ++p) {
    const double* x = points.row(p).data();
    indices.clear();
    values.clear();
    model->grid().ForEachLocal(x, x, [&](int index, double value, const double*) {
      indices.push_back(index);
      values.push_back(value);
    });
    const Eigen::Map<const Eigen::VectorXd> state(x, points.cols());
    const bool trained = extrapolate || !source.is_spline() ||
                         ((state.array() >= source.grid().lower().array()).all() &&
                          (state.array() <= source.grid().upper().array()).all());
    const double target =
        trained ? source.Value(x) - state.dot(model->quadratic() * state) : 0.0;
    if (!std::isfinite(target)) {
      *error = "the initial model's V is not finite at a collocation point";
      return false;
    }
    SplineRow row;
    row.Locate(layout, indices);
    const std::vector<double*> blocks = row.Pointers(layout, places.data());
    problem.AddResidualBlock(new SplineValueResidual(std::move(row), values, target, &layout),
                             nullptr, blocks);
  }
  SetOriginManifold(layout, places.data(), &problem);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  UseDissectionOrdering(model->grid(), layout, places.data(), problem, &options);
  if (exact) options.initial_trust_region_radius = 1e16;
  options.max_num_iterations = 2;
  options.num_threads = num_threads;
  options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  FromPlaces(layout, places, model->mutable_beta());
  if (!summary.IsSolutionUsable() || !model->beta().allFinite()) {
    *error = "projecting the initial model onto the spline grid: " + summary.message;
    return false;
  }
  return true;
}

// sqrt(lambda) c: one block's share of the paper's lambda ||beta||^2.
class BlockPrior final : public ceres::CostFunction {
 public:
  BlockPrior(double scale, int size) : scale_(scale) {
    set_num_residuals(size);
    mutable_parameter_block_sizes()->assign(1, size);
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const int size = num_residuals();
    for (int k = 0; k < size; ++k) residuals[k] = scale_ * parameters[0][k];
    if (jacobians != nullptr && jacobians[0] != nullptr) {
      std::fill(jacobians[0], jacobians[0] + size * size, 0.0);
      for (int k = 0; k < size; ++k) jacobians[0][k * size + k] = scale_;
    }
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
