#include "xtfc/lqr.h"

#include <cmath>

#include "gtest/gtest.h"
#include "problems/double_integrator.h"
#include "problems/nonlinear.h"
#include "xtfc/problem.h"

namespace xtfc {
namespace {

// The double integrator's Riccati solution in closed form (problems/double_integrator.h) for
// several weights. dgees on a 4x4 Hamiltonian is backward stable: 1e-12 relative is ample.
TEST(Lqr, DoubleIntegratorClosedForm) {
  for (double q : {0.5, 1.0, 3.0}) {
    for (double rho : {0.1, 0.5, 2.0}) {
      DoubleIntegrator problem;
      problem.state_weight = q;
      problem.control_weight(0, 0) = rho;
      const Linearization lin = Linearize(problem);
      const LqrResult lqr = SolveLqr(lin.a, lin.b, lin.q, lin.r);
      ASSERT_TRUE(lqr.success) << lqr.message;
      const double p12 = std::sqrt(q * rho);
      const double p22 = std::sqrt(rho * (q + 2 * p12));
      const double p11 = p12 * p22 / rho;
      EXPECT_NEAR(lqr.p(0, 0), p11, 1e-12 * p11);
      EXPECT_NEAR(lqr.p(0, 1), p12, 1e-12 * p11);
      EXPECT_NEAR(lqr.p(1, 1), p22, 1e-12 * p11);
      EXPECT_NEAR(lqr.k(0, 0), p12 / rho, 1e-11 * p11 / rho);
      EXPECT_LT(lqr.riccati_residual, 1e-12 * p11);
      EXPECT_LT(lqr.eigenvalues.real().maxCoeff(), 0);
    }
  }
}

// The paper's values: P = [[sqrt3/2, 1/2], [1/2, sqrt3/2]], K = [1, sqrt 3].
TEST(Lqr, DoubleIntegratorPaper) {
  const Linearization lin = Linearize(DoubleIntegrator());
  const LqrResult lqr = SolveLqr(lin.a, lin.b, lin.q, lin.r);
  ASSERT_TRUE(lqr.success);
  EXPECT_NEAR(lqr.p(0, 0), std::sqrt(3.0) / 2, 1e-13);
  EXPECT_NEAR(lqr.p(0, 1), 0.5, 1e-13);
  EXPECT_NEAR(lqr.k(0, 1), std::sqrt(3.0), 1e-12);
}

// B(0) = 0 with A Hurwitz: the Lyapunov equation, whose solution for Problem 2 is V*.
TEST(Lqr, ZeroInputMatrixWithStableDriftIsLyapunov) {
  const Linearization lin = Linearize(Nonlinear());
  EXPECT_EQ(lin.b.norm(), 0.0);
  const LqrResult lqr = SolveLqr(lin.a, lin.b, lin.q, lin.r);
  ASSERT_TRUE(lqr.success) << lqr.message;
  EXPECT_NEAR(lqr.p(0, 0), 0.5, 1e-13);
  EXPECT_NEAR(lqr.p(0, 1), 0.0, 1e-13);
  EXPECT_NEAR(lqr.p(1, 1), 1.0, 1e-13);
}

TEST(Lqr, RejectsUnstabilisable) {
  // x' = x with no input: no stabilising solution exists.
  Eigen::MatrixXd a(1, 1), b(1, 1), q(1, 1), r(1, 1);
  a << 1.0;
  b << 0.0;
  q << 1.0;
  r << 1.0;
  const LqrResult lqr = SolveLqr(a, b, q, r);
  EXPECT_FALSE(lqr.success);
  EXPECT_NE(lqr.message.find("stabilisable"), std::string::npos) << lqr.message;
}

// A random stabilisable system: the Riccati residual vanishes and A - BK is Hurwitz.
TEST(Lqr, RandomSystemSatisfiesRiccati) {
  srand(7);
  const Eigen::MatrixXd a = Eigen::MatrixXd::Random(4, 4);
  const Eigen::MatrixXd b = Eigen::MatrixXd::Random(4, 2);
  const Eigen::MatrixXd l = Eigen::MatrixXd::Random(4, 4);
  const Eigen::MatrixXd q = l * l.transpose() + Eigen::MatrixXd::Identity(4, 4);
  const Eigen::MatrixXd r = Eigen::Vector2d(1.0, 2.0).asDiagonal();
  const LqrResult lqr = SolveLqr(a, b, q, r);
  ASSERT_TRUE(lqr.success) << lqr.message;
  EXPECT_LT(lqr.riccati_residual, 1e-10 * lqr.p.norm());
  EXPECT_LT((lqr.p - lqr.p.transpose()).norm(), 1e-12 * lqr.p.norm());
  EXPECT_GT(lqr.p.selfadjointView<Eigen::Lower>().eigenvalues().minCoeff(), 0);
}

}  // namespace
}  // namespace xtfc
