#include "xtfc/spline_grid.h"

namespace xtfc {

SplineGrid::SplineGrid(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                       const Eigen::VectorXi& cells)
    : lower_(lower), upper_(upper), cells_(cells) {
  const int n = static_cast<int>(lower.size());
  CHECK_GT(n, 0);
  CHECK_LE(n, kMaxSplineStates);
  CHECK_EQ(upper.size(), n);
  CHECK_EQ(cells.size(), n);
  CHECK_LE(CountCoefficients(cells), kMaxSplineCoefficients);
  width_.resize(n);
  stride_.resize(n);
  for (int i = 0; i < n; ++i) {
    CHECK(lower[i] < upper[i]) << "axis " << i;
    CHECK_GE(cells[i], 1);
    width_[i] = (upper[i] - lower[i]) / cells[i];
  }
  int stride = 1;
  for (int i = n - 1; i >= 0; --i) {
    stride_[i] = stride;
    stride *= cells[i] + 3;
  }
  num_coefficients_ = stride;
}

Eigen::VectorXi SplineGrid::CellsFor(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                                     const Eigen::VectorXd& scale, double spacing) {
  Eigen::VectorXi cells(lower.size());
  for (int i = 0; i < lower.size(); ++i) {
    // A hair below an integer ratio is that integer: a box of exactly k widths gets k cells.
    const double ratio = (upper[i] - lower[i]) / (spacing * scale[i]);
    const double count = std::ceil(ratio * (1 - 1e-12));
    cells[i] = static_cast<int>(std::min(std::max(count, 1.0), 1e9));
  }
  return cells;
}

double SplineGrid::CountCoefficients(const Eigen::VectorXi& cells) {
  double count = 1;
  for (int i = 0; i < cells.size(); ++i) count *= cells[i] + 3.0;
  return count;
}

}  // namespace xtfc
