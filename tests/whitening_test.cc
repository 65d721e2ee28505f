#include "xtfc/whitening.h"

#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include "tests/test_problems.h"
#include "xtfc/solver.h"

namespace xtfc {
namespace {

// A random, well-conditioned whitening of size n.
Whitening RandomWhitening(int n, uint64_t seed) {
  std::mt19937_64 engine(seed);
  std::uniform_real_distribution<double> uniform(-0.3, 0.3);
  Whitening w;
  w.scale = Eigen::VectorXd::Constant(n, 2.0);
  w.r = Eigen::MatrixXd::Zero(n, n);
  for (int j = 0; j < n; ++j) {
    w.scale[j] += uniform(engine);
    for (int i = 0; i < j; ++i) w.r(i, j) = uniform(engine);
    w.r(j, j) = 1.5 + uniform(engine);
  }
  return w;
}

TEST(Whitening, MapsAreInversesAndRowsMatchTheDefinition) {
  const int n = 7;
  Whitening w = RandomWhitening(n, 3);
  // Entries below the diagonal are ignored (dgels leaves Householder vectors there).
  w.r(5, 1) = 1e3;
  ASSERT_TRUE(w.IsValid());
  const Eigen::MatrixXd r = w.r.triangularView<Eigen::Upper>();
  const Eigen::VectorXd gamma = Eigen::VectorXd::LinSpaced(n, -1.0, 2.0);
  const Eigen::VectorXd beta = w.ToBeta(gamma);
  // beta = S^-1 R^-1 gamma, checked by multiplying back.
  EXPECT_LT((r * w.scale.asDiagonal() * beta - gamma).norm(), 1e-13);
  EXPECT_LT((w.ToGamma(beta) - gamma).norm(), 1e-13);

  // Rows j -> j S^-1 R^-1: multiplying by R S gives the rows back.
  const int rows = 5;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> block(rows, n);
  for (int k = 0; k < rows; ++k) block.row(k) = Eigen::RowVectorXd::LinSpaced(n, k, 3.0 * k + 1);
  const Eigen::MatrixXd original = block;
  w.WhitenRows(rows, block.data());
  EXPECT_LT((Eigen::MatrixXd(block) * r * w.scale.asDiagonal() - original).norm(), 1e-12);
}

TEST(Whitening, RejectsSingularOrMismatchedFactors) {
  Whitening w = RandomWhitening(4, 5);
  EXPECT_TRUE(w.IsValid());
  w.r(2, 2) = 0;
  EXPECT_FALSE(w.IsValid());
  w = RandomWhitening(4, 5);
  w.scale[1] = std::nan("");
  EXPECT_FALSE(w.IsValid());
  w = RandomWhitening(4, 5);
  w.r.conservativeResize(4, 3);
  EXPECT_FALSE(w.IsValid());
  EXPECT_FALSE(Whitening().IsValid());
}

// R^T R gains (target - floor) I, R stays upper triangular, and the maps stay consistent.
TEST(Whitening, RaiseFloorAddsToTheGramMatrix) {
  const int n = 9;
  Whitening w = RandomWhitening(n, 11);
  w.floor = 0.05;
  w.r(6, 2) = 5.0;  // below the diagonal: ignored
  const Eigen::MatrixXd r = w.r.triangularView<Eigen::Upper>();
  Whitening raised = w;
  ASSERT_TRUE(raised.RaiseFloor(0.25));
  EXPECT_EQ(raised.floor, 0.25);
  EXPECT_EQ(raised.scale, w.scale);
  EXPECT_TRUE(raised.IsValid());
  EXPECT_EQ(Eigen::MatrixXd(raised.r.triangularView<Eigen::StrictlyLower>()).norm(), 0.0);
  const Eigen::MatrixXd expected =
      r.transpose() * r + (0.25 - 0.05) * Eigen::MatrixXd::Identity(n, n);
  EXPECT_LT((raised.r.transpose() * raised.r - expected).norm(), 1e-13 * expected.norm());
  const Eigen::VectorXd gamma = Eigen::VectorXd::LinSpaced(n, -2.0, 1.0);
  EXPECT_LT((raised.ToGamma(raised.ToBeta(gamma)) - gamma).norm(), 1e-13);

  // Not above the current floor: unchanged.
  Whitening same = raised;
  ASSERT_TRUE(same.RaiseFloor(0.1));
  ASSERT_TRUE(same.RaiseFloor(0.25));
  EXPECT_EQ(same.r, raised.r);
  EXPECT_EQ(same.floor, 0.25);
  // Not a number: refused, unchanged.
  EXPECT_FALSE(same.RaiseFloor(std::nan("")));
  EXPECT_FALSE(same.RaiseFloor(INFINITY));
  EXPECT_EQ(same.r, raised.r);
  EXPECT_EQ(same.floor, 0.25);
  // R not matching the scales: refused, unchanged.
  Whitening mismatched = w;
  mismatched.r.conservativeResize(n, n - 1);
  EXPECT_FALSE(mismatched.RaiseFloor(1.0));
  EXPECT_EQ(mismatched.floor, 0.05);
}

// The QR of a policy-iteration step records its floor, and the refinement raises it to
// SolverOptions::whitening_floor.
TEST(Whitening, FactorRecordsItsFloor) {
  const Nonlinear problem;
  const ValueModel model = testing::RandomModel(problem, 12, 7);
  const CollocationSet<2, 1> set(problem, model, testing::RandomPoints(problem, 300, 8));
  const ControlLaw<1> law = MakeControlLaw(problem);
  Whitening whitening;
  std::string error;
  ASSERT_TRUE(ComputeWhitening(set, law, 0.0, 1e-28, model, &whitening, &error)) << error;
  EXPECT_EQ(whitening.floor, 1e-28);
  Whitening raised = whitening;
  ASSERT_TRUE(raised.RaiseFloor(1e-6));
  // The same as a QR made with that floor in the first place.
  Whitening direct;
  ASSERT_TRUE(ComputeWhitening(set, law, 0.0, 1e-6, model, &direct, &error)) << error;
  const Eigen::MatrixXd a = raised.r.triangularView<Eigen::Upper>();
  const Eigen::MatrixXd b = direct.r.triangularView<Eigen::Upper>();
  // R is unique up to the signs of its rows; compare the Gram matrices.
  EXPECT_LT((a.transpose() * a - b.transpose() * b).norm(), 1e-12 * (b.transpose() * b).norm());
}

// The whitened residual blocks against the raw ones, on more points than one chunk (so that a
// chunk boundary and a partial last chunk are crossed), for both raw Jacobians.
class WhitenedHjbTest : public ::testing::TestWithParam<JacobianType> {};

TEST_P(WhitenedHjbTest, ResidualsAndRowsAreTheRawOnesInGamma) {
  const Nonlinear problem;
  const ValueModel model = testing::RandomModel(problem, 12, 7);
  const int num_points = kWhitenedChunk + 190;
  const CollocationSet<2, 1> set(problem, model, testing::RandomPoints(problem, num_points, 8));
  const ControlLaw<1> law = MakeControlLaw(problem);
  Whitening whitening;
  std::string error;
  ASSERT_TRUE(ComputeWhitening(set, law, 0.0, 1e-32, model, &whitening, &error)) << error;
  ASSERT_TRUE(whitening.IsValid());
  WhitenedHjb<2, 1> whitened(&set, &model, &law, whitening, GetParam());
  // gamma starts at the model's beta.
  EXPECT_LT((whitened.CurrentBeta() - model.beta()).norm(), 1e-12 * model.beta().norm());
  whitened.PrepareForEvaluation(true, true);

  const int n = model.num_hidden();
  const Eigen::MatrixXd r = whitening.r.triangularView<Eigen::Upper>();
  Eigen::MatrixXd whitened_rows(num_points, n);
  for (int i = 0; i < num_points; ++i) {
    const HjbCostFunction<2, 1> raw(&set, &model, &law, i);
    const double* parameters[] = {model.beta().data()};
    Eigen::VectorXd raw_row(n);
    double* raw_jacobians[] = {raw_row.data()};
    double raw_res = 0;
    ASSERT_TRUE(raw.Evaluate(parameters, &raw_res, raw_jacobians));

    const WhitenedHjbCostFunction<2, 1> cost(&whitened, i);
    const double* gamma[] = {whitened.gamma()};
    Eigen::VectorXd row(n);
    double* jacobians[] = {row.data()};
    double res = 0;
    ASSERT_TRUE(cost.Evaluate(gamma, &res, jacobians));
    EXPECT_NEAR(res, raw_res, 1e-12 * (1 + std::abs(raw_res))) << i;
    // row = raw S^-1 R^-1, i.e. row R S = raw.
    const Eigen::VectorXd back = (row.transpose() * r * whitening.scale.asDiagonal()).transpose();
    EXPECT_LT((back - raw_row).norm(), 1e-9 * (1 + raw_row.norm())) << i;
    whitened_rows.row(i) = row.transpose();
  }
  // At the point of its QR the whitened Jacobian has orthonormal columns (this small, random
  // model is well conditioned, so the damping rows of the QR do not show).
  const Eigen::MatrixXd gram = whitened_rows.transpose() * whitened_rows;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(n, n)).norm(), 1e-8);
}

// Central differences in gamma, with the callback told of every new point as Ceres does.
TEST_P(WhitenedHjbTest, RowsAreTheDerivativeInGamma) {
  DoubleIntegrator problem;
  const ValueModel model = testing::RandomModel(problem, 9, 11);
  const CollocationSet<2, 1> set(problem, model, testing::RandomPoints(problem, 40, 12));
  const ControlLaw<1> law = MakeControlLaw(problem);
  Whitening whitening;
  std::string error;
  ASSERT_TRUE(ComputeWhitening(set, law, 0.0, 1e-32, model, &whitening, &error)) << error;
  WhitenedHjb<2, 1> whitened(&set, &model, &law, whitening, GetParam());
  const int n = model.num_hidden();
  Eigen::Map<Eigen::VectorXd> gamma(whitened.gamma(), n);
  const Eigen::VectorXd gamma0 = gamma;
  const auto residual = [&](int i) {
    whitened.PrepareForEvaluation(false, true);
    double res = 0;
    EXPECT_TRUE(whitened.Evaluate(i, &res, nullptr));
    return res;
  };
  const double h = 1e-6;
  for (int i : {0, 17, 39}) {
    gamma = gamma0;
    whitened.PrepareForEvaluation(true, true);
    Eigen::VectorXd row(n);
    double res = 0;
    ASSERT_TRUE(whitened.Evaluate(i, &res, row.data()));
    for (int k = 0; k < n; ++k) {
      gamma = gamma0;
      gamma[k] += h;
      const double plus = residual(i);
      gamma[k] -= 2 * h;
      const double minus = residual(i);
      // The residual is quadratic in gamma (no limits), so central differences are exact up to
      // rounding of residuals of size ~1 over 2h.
      EXPECT_NEAR((plus - minus) / (2 * h), row[k], 1e-7) << i << " " << k;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(BothJacobians, WhitenedHjbTest,
                         ::testing::Values(JacobianType::kStructured, JacobianType::kAutoDiff));

// Ceres' evaluation threads each keep their own chunk of rows: two threads give the answer one
// does.
TEST(WhitenedHjb, TwoThreadsAgreeWithOne) {
  const Detumbling problem;
  SolverOptions options;
  options.model.num_hidden = 60;
  options.num_points = 3 * kWhitenedChunk;
  options.policy_iterations = 0;
  options.residual_tolerance = 0;
  options.ceres.max_num_iterations = 3;
  ValueModel one, two;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &one, &summary)) << summary.message;
  EXPECT_TRUE(summary.whitened);
  options.ceres.num_threads = 2;
  ASSERT_TRUE(Solve(problem, options, &two, &summary)) << summary.message;
  // Equal up to the order in which Ceres sums the cost over threads. That rounding is amplified
  // in beta's poorly determined directions (measured 2.5e-8 relative), which V hardly sees
  // (measured 6e-11 on V up to ~30).
  EXPECT_LT((one.beta() - two.beta()).norm(), 1e-6 * one.beta().norm());
  std::mt19937 random(3);
  std::uniform_real_distribution<double> uniform(-1, 1);
  for (int k = 0; k < 200; ++k) {
    const double x[3] = {uniform(random), uniform(random), uniform(random)};
    EXPECT_NEAR(one.Value(x), two.Value(x), 1e-9);
  }
}

}  // namespace
}  // namespace xtfc
