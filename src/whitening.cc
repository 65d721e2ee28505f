#include "xtfc/whitening.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <vector>
#include "src/lapack.h"

namespace xtfc {

bool Whitening::IsValid() const {
  const int n = size();
  if (n == 0 || r.rows() != n || r.cols() != n) return false;
  for (int j = 0; j < n; ++j) {
    if (!std::isfinite(scale[j]) || scale[j] == 0) return false;
    if (!std::isfinite(r(j, j)) || r(j, j) == 0) return false;
  }
  return true;
}

Eigen::VectorXd Whitening::ToBeta(const Eigen::VectorXd& gamma) const {
  CHECK_EQ(gamma.size(), size());
  Eigen::VectorXd beta = gamma;
  const int n = size();
  const int one = 1;
  dtrsv_("U", "N", "N", &n, r.data(), &n, beta.data(), &one);
  return beta.cwiseQuotient(scale);
}

Eigen::VectorXd Whitening::ToGamma(const Eigen::VectorXd& beta) const {
  CHECK_EQ(beta.size(), size());
  Eigen::VectorXd gamma = beta.cwiseProduct(scale);
  const int n = size();
  const int one = 1;
  dtrmv_("U", "N", "N", &n, r.data(), &n, gamma.data(), &one);
  return gamma;
}

void Whitening::WhitenRows(int rows, double* block) const {
  const int n = size();
  if (rows <= 0) return;
  // Row-major rows x n is column-major n x rows: J S^-1 R^-1 = X  <=>  R^T X^T = S^-1 J^T.
  for (int k = 0; k < rows; ++k) {
    Eigen::Map<Eigen::VectorXd> row(block + static_cast<size_t>(k) * n, n);
    row.array() /= scale.array();
  }
  const double one = 1.0;
  dtrsm_("L", "U", "T", "N", &n, &rows, &one, r.data(), &n, block, &n);
}

bool Whitening::RaiseFloor(double target) {
  if (!std::isfinite(target)) return false;
  if (!(target > floor)) return true;
  const int n = size();
  if (r.rows() != n || r.cols() != n) return false;
  if (n == 0) {
    floor = target;
    return true;
  }
  Eigen::MatrixXd a = r.triangularView<Eigen::Upper>();
  Eigen::MatrixXd b = Eigen::MatrixXd::Identity(n, n) * std::sqrt(target - floor);
  const int nb = std::min(n, 64);
  Eigen::MatrixXd t(nb, n);
  std::vector<double> work(static_cast<size_t>(nb) * n);
  int info = 0;
  dtpqrt_(&n, &n, &n, &nb, a.data(), &n, b.data(), &n, t.data(), &nb, work.data(), &info);
  if (info != 0 || !a.allFinite()) return false;
  r = a.triangularView<Eigen::Upper>();
  floor = target;
  return true;
}

namespace internal {

uint64_t NextWhiteningStamp() {
  static std::atomic<uint64_t> next{0};
  return ++next;
}

}  // namespace internal
}  // namespace xtfc
