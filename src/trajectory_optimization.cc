#include "xtfc/trajectory_optimization.h"

#include <sstream>

#include "ceres/types.h"

namespace xtfc {

bool TrajectoryOptimizerOptions::IsValid(std::string* error) const {
  std::ostringstream out;
  if (!(std::isfinite(horizon) && horizon >= 0)) {
    out << "horizon must be non-negative and finite, got " << horizon;
  } else if (!(std::isfinite(max_horizon) && max_horizon > 0 && max_horizon <= 1e6)) {
    out << "max_horizon must be in (0, 1e6], got " << max_horizon;
  } else if (!(terminal_ratio > 0 && terminal_ratio < 1)) {
    out << "terminal_ratio must be in (0, 1), got " << terminal_ratio;
  } else if (num_intervals < 2 || num_intervals > 100000) {
    out << "num_intervals must be in [2, 100000], got " << num_intervals;
  } else if (!(step_growth >= 1 && step_growth <= 1e4)) {
    out << "step_growth must be in [1, 1e4], got " << step_growth;
  } else if (!(tolerance > 0 && tolerance < 1)) {
    out << "tolerance must be in (0, 1), got " << tolerance;
  } else if (max_refinements < 0 || max_refinements > 8) {
    // Each refinement doubles the mesh: 8 of them multiply it by 256.
    out << "max_refinements must be in [0, 8], got " << max_refinements;
  } else if (max_horizon_doublings < 0 || max_horizon_doublings > 10) {
    out << "max_horizon_doublings must be in [0, 10], got " << max_horizon_doublings;
  } else if (!(defect_tolerance > 0 && defect_tolerance < 1)) {
    out << "defect_tolerance must be in (0, 1), got " << defect_tolerance;
  } else if (max_outer_iterations < 1 || max_num_iterations < 1) {
    out << "max_outer_iterations and max_num_iterations must be positive";
  } else {
    return true;
  }
  *error = out.str();
  return false;
}

namespace internal {

std::vector<double> GeometricMesh(double horizon, int intervals, double growth) {
  // Steps h q^k, k = 0..K-1, with q^(K-1) = growth and sum = horizon.
  const double q = intervals > 1 ? std::pow(growth, 1.0 / (intervals - 1)) : 1.0;
  std::vector<double> steps(intervals);
  double sum = 0;
  for (int k = 0; k < intervals; ++k) sum += steps[k] = std::pow(q, k);
  std::vector<double> t(intervals + 1, 0.0);
  for (int k = 0; k < intervals; ++k) t[k + 1] = t[k] + horizon * steps[k] / sum;
  t.back() = horizon;
  return t;
}

std::vector<double> RefineMesh(const std::vector<double>& t) {
  std::vector<double> finer;
  finer.reserve(2 * t.size());
  for (size_t k = 0; k + 1 < t.size(); ++k) {
    finer.push_back(t[k]);
    finer.push_back(0.5 * (t[k] + t[k + 1]));
  }
  finer.push_back(t.back());
  return finer;
}

std::vector<double> ExtendMesh(const std::vector<double>& t, double horizon) {
  std::vector<double> longer = t;
  const double step = t.size() > 1 ? t.back() - t[t.size() - 2] : horizon;
  const int extra = static_cast<int>(std::ceil((horizon - t.back()) / step - 1e-9));
  const double end = t.back();
  for (int k = 1; k <= extra; ++k) longer.push_back(end + (horizon - end) * k / extra);
  return longer;
}

std::vector<double> Interpolate(const std::vector<double>& t, const std::vector<double>& values,
                                int cols, const std::vector<double>& at) {
  std::vector<double> out(at.size() * cols);
  const int last = static_cast<int>(t.size()) - 1;
  int k = 0;
  for (size_t j = 0; j < at.size(); ++j) {
    const double s = at[j];
    while (k + 1 < last && t[k + 1] < s) ++k;
    double w = 0;
    int a = k, b = std::min(k + 1, last);
    if (s <= t.front()) {
      a = b = 0;
    } else if (s >= t.back()) {
      a = b = last;
    } else if (t[b] > t[a]) {
      w = (s - t[a]) / (t[b] - t[a]);
    }
    for (int c = 0; c < cols; ++c) {
      out[j * cols + c] = (1 - w) * values[a * cols + c] + w * values[b * cols + c];
    }
  }
  return out;
}

ceres::LinearSolverType ShootingLinearSolver() {
  // The normal equations are block banded: SuiteSparse's Cholesky (Debian's Ceres has it),
  // else Eigen's sparse Cholesky.
  return ceres::SPARSE_NORMAL_CHOLESKY;
}

}  // namespace internal
}  // namespace xtfc
