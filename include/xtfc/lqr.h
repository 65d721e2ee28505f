// Continuous-time LQR: the stabilising solution of the algebraic Riccati equation
//
//   A^T P + P A - P B R^-1 B^T P + Q = 0,   K = R^-1 B^T P,   A - B K Hurwitz,
//
// for the problem's linearisation at the origin (problem.h). xtfc uses it for the `lqr` warm
// start (V0 = x^T P x) and to check that a learned value function is on the stabilising branch
// of the HJB (its Hessian at 0 must equal 2 P).
//
// Method: ordered real Schur form of the Hamiltonian [[A, -B R^-1 B^T], [-Q, -A^T]] (LAPACK
// dgees with the stable eigenvalues first), P = U21 U11^-1 (Laub, 1979). When B = 0 the equation
// is the Lyapunov equation A^T P + P A + Q = 0: it has the solution when A itself is Hurwitz
// (as in the paper's Problem 2) and is rejected otherwise, as is any (A, B) that is not
// stabilisable or any Hamiltonian with eigenvalues on the imaginary axis.
//
//   xtfc::LqrResult lqr = xtfc::SolveLqr(lin.a, lin.b, lin.q, lin.r);
//   if (!lqr.success) std::cerr << lqr.message;
//
// problem.h's SolveLqr(problem) linearises a problem first; a run does that once (the solver's
// Summary::lqr) and hands the result to every later step that takes an `const LqrResult* lqr`.

#ifndef XTFC_LQR_H_
#define XTFC_LQR_H_

#include <string>

#include "Eigen/Core"

namespace xtfc {

struct LqrResult {
  bool success = false;
  std::string message;           // why it failed
  Eigen::MatrixXd p;             // n x n, symmetric positive semi-definite
  Eigen::MatrixXd k;             // m x n, u = -K x
  Eigen::VectorXcd eigenvalues;  // of A - B K
  double riccati_residual = 0;   // max abs entry of the Riccati residual
  // Derived once here for the steps that use them (trajectory optimisation, the training region,
  // the rollouts), so that a run solves the Riccati equation once.
  Eigen::MatrixXd p_root;        // U with U^T U = P
  double slowest_rate = 0;       // min |Re| of the eigenvalues of A - B K
  double closed_loop_norm = 0;   // |A - B K|_2: the fastest linear time scale
};

LqrResult SolveLqr(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                   const Eigen::MatrixXd& r);

// The eigenvalues of a square matrix. Here rather than in the headers that need them: Eigen's
// nonsymmetric eigensolver is compiled once, in the library, not in every user's translation unit.
Eigen::VectorXcd Eigenvalues(const Eigen::MatrixXd& a);

}  // namespace xtfc

#endif  // XTFC_LQR_H_
