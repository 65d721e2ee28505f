#include "xtfc/lqr.h"

#include <cmath>
#include <sstream>
#include <vector>

#include "Eigen/Cholesky"
#include "Eigen/Eigenvalues"
#include "Eigen/LU"
#include "glog/logging.h"
#include "src/lapack.h"

namespace xtfc {
namespace {

int IsStable(const double* real, const double* /*imag*/) { return *real < 0.0 ? 1 : 0; }

}  // namespace

LqrResult SolveLqr(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                   const Eigen::MatrixXd& r) {
  LqrResult result;
  const int n = static_cast<int>(a.rows());
  const int m = static_cast<int>(b.cols());
  CHECK_EQ(a.cols(), n);
  CHECK_EQ(b.rows(), n);
  CHECK_EQ(q.rows(), n);
  CHECK_EQ(r.rows(), m);
  Eigen::LLT<Eigen::MatrixXd> r_llt(r);
  if (r_llt.info() != Eigen::Success) {
    result.message = "R is not positive definite";
    return result;
  }
  const Eigen::MatrixXd g = b * r_llt.solve(b.transpose());
  Eigen::MatrixXd hamiltonian(2 * n, 2 * n);
  hamiltonian << a, -g, -q, -a.transpose();

  // The Hamiltonian's eigenvalues come in pairs (l, -l); an eigenvalue within this distance of
  // the imaginary axis (relative to the matrix's size) means no stabilising solution exists or
  // it is too ill-conditioned to trust.
  const double scale = std::max(1.0, hamiltonian.cwiseAbs().maxCoeff());
  const int dim = 2 * n;
  int sdim = 0;
  int info = 0;
  std::vector<double> wr(dim), wi(dim), work(1);
  std::vector<int> bwork(dim);
  Eigen::MatrixXd schur = hamiltonian;
  Eigen::MatrixXd vectors(dim, dim);
  int lwork = -1;
  dgees_("V", "S", IsStable, &dim, schur.data(), &dim, &sdim, wr.data(), wi.data(),
         vectors.data(), &dim, work.data(), &lwork, bwork.data(), &info);
  lwork = static_cast<int>(work[0]);
  work.resize(lwork);
  dgees_("V", "S", IsStable, &dim, schur.data(), &dim, &sdim, wr.data(), wi.data(),
         vectors.data(), &dim, work.data(), &lwork, bwork.data(), &info);
  if (info != 0) {
    result.message = "LAPACK dgees failed on the Hamiltonian matrix (info " +
                     std::to_string(info) + ")";
    return result;
  }
  for (int i = 0; i < dim; ++i) {
    if (std::abs(wr[i]) <= 1e-10 * scale) {
      std::ostringstream out;
      out << "the Hamiltonian has an eigenvalue on the imaginary axis (" << wr[i] << " + "
          << wi[i] << "i): (A, B) is not stabilisable or (Q, A) not detectable at the origin"
          << (g.norm() == 0 ? " (B(0) = 0 and A(0) is not Hurwitz)" : "");
      result.message = out.str();
      return result;
    }
  }
  if (sdim != n) {
    result.message = "the Hamiltonian has " + std::to_string(sdim) +
                     " stable eigenvalues instead of " + std::to_string(n);
    return result;
  }
  const Eigen::MatrixXd u11 = vectors.topLeftCorner(n, n);
  const Eigen::MatrixXd u21 = vectors.bottomLeftCorner(n, n);
  Eigen::FullPivLU<Eigen::MatrixXd> lu(u11.transpose());
  if (!lu.isInvertible()) {
    result.message =
        "no stabilising Riccati solution: (A, B) is not stabilisable or (Q, A) not detectable at "
        "the origin (U11 singular)";
    return result;
  }
  // P = U21 U11^-1, i.e. U11^T P^T = U21^T.
  Eigen::MatrixXd p = lu.solve(u21.transpose()).transpose();
  p = 0.5 * (p + p.transpose()).eval();
  result.p = p;
  result.k = r_llt.solve(b.transpose() * p);
  result.eigenvalues = (a - b * result.k).eigenvalues();
  const Eigen::MatrixXd riccati = a.transpose() * p + p * a - p * g * p + q;
  result.riccati_residual = riccati.cwiseAbs().maxCoeff();
  if (result.eigenvalues.real().maxCoeff() >= 0) {
    result.message = "the Riccati solution does not stabilise A - B K";
    return result;
  }
  // U = diag(sqrt(eig)) V^T: P may be only semi-definite, where Cholesky would fail.
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(p);
  result.p_root = eig.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal() *
                  eig.eigenvectors().transpose();
  result.slowest_rate = result.eigenvalues.real().cwiseAbs().minCoeff();
  result.closed_loop_norm = (a - b * result.k).operatorNorm();
  result.success = true;
  return result;
}

Eigen::VectorXcd Eigenvalues(const Eigen::MatrixXd& a) { return a.eigenvalues(); }

}  // namespace xtfc
