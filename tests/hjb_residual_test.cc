#include "xtfc/hjb_residual.h"

#include <cmath>
#include <memory>
#include <thread>
#include <vector>

#include "tests/test_problems.h"

namespace xtfc {
namespace {

// res = Vx . A + r + p . u + g(u) worked by hand for the double integrator at x = (1, 2) with
// Vx = (3, 4): p = 4, u = -1/2 * 4 / 0.5 = -4, res = 3 * 2 + 0.5 * 5 + 4 * (-4) + 0.5 * 16 = 0.5.
TEST(HjbResidual, ByHand) {
  const DoubleIntegrator problem;
  const ControlLaw<1> law = MakeControlLaw(problem);
  const double x[2] = {1.0, 2.0};
  double a[2], b[2];
  problem.Drift(x, a);
  problem.InputMatrix(x, b);
  const double vx[2] = {3.0, 4.0};
  double u;
  const double res = HjbResidual<double, 2, 1>(law, a, b, problem.StateCost(x), vx, &u);
  EXPECT_DOUBLE_EQ(res, 0.5);
  EXPECT_DOUBLE_EQ(u, -4.0);
}

// With control limits the structured Jacobian still equals the autodiff one (the envelope
// theorem holds for the clamp and the tanh saturation), on random points and beta.
TEST(HjbResidual, StructuredMatchesAutoDiffWithLimits) {
  for (ControlLimitType type : {ControlLimitType::kClip, ControlLimitType::kTanh}) {
    Nonlinear problem;
    problem.control_limits.type = type;
    problem.control_limits.lower[0] = -0.5;
    problem.control_limits.upper[0] = 0.5;
    ValueModel model = testing::RandomModel(problem, 50, 4);
    *model.mutable_beta() *= 30.0;  // large enough a gradient to saturate u at many points
    const PointMatrix points = testing::RandomPoints(problem, 50, 9);
    const CollocationSet<2, 1> set(problem, model, points);
    const ControlLaw<1> law = MakeControlLaw(problem);
    const double* parameters[] = {model.beta().data()};
    int saturated = 0;
    for (int i = 0; i < set.num_points(); ++i) {
      std::unique_ptr<ceres::CostFunction> autodiff(MakeAutoDiffHjbCost(&set, &model, &law, i));
      const HjbCostFunction<2, 1> structured(&set, &model, &law, i);
      double ra, rs;
      std::vector<double> ja(50), js(50);
      double* pa[] = {ja.data()};
      double* ps[] = {js.data()};
      ASSERT_TRUE(autodiff->Evaluate(parameters, &ra, pa));
      ASSERT_TRUE(structured.Evaluate(parameters, &rs, ps));
      EXPECT_NEAR(ra, rs, 1e-10 * std::max(1.0, std::abs(ra)));
      const Eigen::Map<Eigen::VectorXd> va(ja.data(), 50), vs(js.data(), 50);
      EXPECT_LT((va - vs).norm(), 1e-10 * va.norm());
      double vx[2], u;
      model.Gradient(set.x(i), vx);
      const double p = set.input(i)[1] * vx[1];
      law.Minimize(&p, &u);
      saturated += std::abs(u) > 0.45;
    }
    // The random beta must drive some points into the limit, or the test proves little.
    EXPECT_GT(saturated, 5) << ControlLimitTypeToString(type);
  }
}

// A set too large to cache its M x N slopes recomputes them per evaluation: the same residuals
// and Jacobian rows to the last bit, from every thread (each has its own scratch row).
TEST(HjbResidual, UncachedSlopesAreTheCachedOnes) {
  const Nonlinear problem;
  ValueModel model = testing::RandomModel(problem, 40, 4);
  const PointMatrix points = testing::RandomPoints(problem, 30, 9);
  const CollocationSet<2, 1> cached(problem, model, points);
  const CollocationSet<2, 1> uncached(problem, model, points, ResidualWeighting::kUniform, 0);
  ASSERT_TRUE(cached.slopes_cached());
  ASSERT_FALSE(uncached.slopes_cached());
  const ControlLaw<1> law = MakeControlLaw(problem);
  auto evaluate = [&](const CollocationSet<2, 1>& set, std::vector<double>* out) {
    out->assign(points.rows() * 41, 0);
    for (int i = 0; i < set.num_points(); ++i) {
      double* row = out->data() + 41 * i;
      ASSERT_TRUE(EvaluateHjbPoint(set, model, law, i, model.beta().data(), row, row + 1));
    }
  };
  std::vector<double> a, b, c;
  evaluate(cached, &a);
  evaluate(uncached, &b);
  EXPECT_EQ(a, b);
  std::thread other([&] { evaluate(uncached, &c); });
  other.join();
  EXPECT_EQ(a, c);
}

TEST(HjbResidual, NonFiniteResidualIsRejected) {
  const DoubleIntegrator problem;
  ValueModel model = testing::RandomModel(problem, 10, 1);
  const PointMatrix points = testing::RandomPoints(problem, 1, 1);
  const CollocationSet<2, 1> set(problem, model, points);
  const ControlLaw<1> law = MakeControlLaw(problem);
  (*model.mutable_beta())[0] = std::nan("");
  const double* parameters[] = {model.beta().data()};
  double res;
  const HjbCostFunction<2, 1> structured(&set, &model, &law, 0);
  EXPECT_FALSE(structured.Evaluate(parameters, &res, nullptr));
  std::unique_ptr<ceres::CostFunction> autodiff(MakeAutoDiffHjbCost(&set, &model, &law, 0));
  EXPECT_FALSE(autodiff->Evaluate(parameters, &res, nullptr));
}

// Relative weights are rbar / (r_i + 0.01 rbar) / sqrt(M), the origin's point (r = 0) included,
// and both cost functions carry them into the residual.
TEST(HjbResidual, RelativeWeights) {
  const DoubleIntegrator problem;
  const ValueModel model = testing::RandomModel(problem, 20, 3);
  PointMatrix points = testing::RandomPoints(problem, 30, 5);
  points.row(0).setZero();
  const CollocationSet<2, 1> uniform(problem, model, points);
  const CollocationSet<2, 1> relative(problem, model, points, ResidualWeighting::kRelative);
  double rbar = 0;
  for (int i = 0; i < points.rows(); ++i) rbar += problem.StateCost(points.row(i).data());
  rbar /= points.rows();
  const ControlLaw<1> law = MakeControlLaw(problem);
  const double* parameters[] = {model.beta().data()};
  for (int i = 0; i < points.rows(); ++i) {
    const double r = problem.StateCost(points.row(i).data());
    const double factor = rbar / (r + 0.01 * rbar);
    EXPECT_DOUBLE_EQ(uniform.weight(i), 1 / std::sqrt(30.0));
    EXPECT_NEAR(relative.weight(i), factor / std::sqrt(30.0), 1e-14 * factor);
    double ru, rr;
    const HjbCostFunction<2, 1> cost_uniform(&uniform, &model, &law, i);
    const HjbCostFunction<2, 1> cost_relative(&relative, &model, &law, i);
    ASSERT_TRUE(cost_uniform.Evaluate(parameters, &ru, nullptr));
    ASSERT_TRUE(cost_relative.Evaluate(parameters, &rr, nullptr));
    EXPECT_NEAR(rr, factor * ru, 1e-12 * (std::abs(factor * ru) + 1e-12));
    std::unique_ptr<ceres::CostFunction> autodiff(MakeAutoDiffHjbCost(&relative, &model, &law, i));
    double ra;
    ASSERT_TRUE(autodiff->Evaluate(parameters, &ra, nullptr));
    EXPECT_NEAR(ra, rr, 1e-12 * (std::abs(rr) + 1e-12));
  }
  EXPECT_DOUBLE_EQ(relative.weight(0), 100 / std::sqrt(30.0));
}

TEST(HjbResidual, Strings) {
  JacobianType t;
  EXPECT_TRUE(StringToJacobianType("AutoDiff", &t));
  EXPECT_EQ(t, JacobianType::kAutoDiff);
  EXPECT_FALSE(StringToJacobianType("numeric", &t));
  ResidualWeighting w;
  EXPECT_TRUE(StringToResidualWeighting("Relative", &w));
  EXPECT_EQ(w, ResidualWeighting::kRelative);
  EXPECT_STREQ(ResidualWeightingToString(ResidualWeighting::kUniform), "uniform");
  EXPECT_FALSE(StringToResidualWeighting("inverse", &w));
}

}  // namespace
}  // namespace xtfc
