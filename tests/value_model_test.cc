#include "xtfc/value_model.h"

#include <random>

#include "ceres/jet.h"
#include "gtest/gtest.h"

namespace xtfc {
namespace {

ValueModel RandomModel(OriginConstraint constraint, Activation activation, int n = 3,
                       uint64_t seed = 5) {
  ValueModelOptions options;
  options.num_hidden = 40;
  options.origin_constraint = constraint;
  options.activation = activation;
  options.seed = seed;
  ValueModel model(options, Eigen::VectorXd::LinSpaced(n, 1.0, 2.0));
  std::mt19937_64 engine(seed);
  std::normal_distribution<double> normal;
  for (int j = 0; j < model.num_hidden(); ++j) (*model.mutable_beta())[j] = normal(engine);
  return model;
}

// The invariants of the constrained expression hold for any beta, to rounding.
TEST(ValueModel, OriginConstraints) {
  for (Activation a : {Activation::kSwish, Activation::kTanh}) {
    const ValueModel value = RandomModel(OriginConstraint::kValue, a);
    const ValueModel both = RandomModel(OriginConstraint::kValueAndGradient, a);
    const double zero[3] = {0, 0, 0};
    EXPECT_EQ(value.Value(zero), 0.0);
    EXPECT_EQ(both.Value(zero), 0.0);
    double g[3];
    both.Gradient(zero, g);
    for (double gi : g) EXPECT_NEAR(gi, 0.0, 1e-15);
    value.Gradient(zero, g);
    EXPECT_GT(std::abs(g[0]) + std::abs(g[1]) + std::abs(g[2]), 1e-3);
  }
}

// Features, slopes, Value and both gradients describe one function: V = phi . beta, grad V =
// W^T (d .* beta), by Jets and by central differences (h = 1e-6: error ~1e-9).
TEST(ValueModel, GradientsAgree) {
  for (OriginConstraint c : {OriginConstraint::kValue, OriginConstraint::kValueAndGradient}) {
    const ValueModel model = RandomModel(c, Activation::kSwish);
    const double x[3] = {0.3, -0.7, 0.45};
    Eigen::VectorXd phi(model.num_hidden()), d(model.num_hidden());
    model.Features(x, phi.data());
    model.FeatureSlopes(x, d.data());
    EXPECT_NEAR(phi.dot(model.beta()), model.Value(x), 1e-13);
    double g[3];
    model.Gradient(x, g);
    const Eigen::Vector3d from_slopes = model.weights().transpose() * (d.cwiseProduct(model.beta()));
    double g_auto[3];
    model.GradientByAutoDiff<3>(x, model.beta().data(), g_auto);
    for (int i = 0; i < 3; ++i) {
      double xp[3] = {x[0], x[1], x[2]}, xm[3] = {x[0], x[1], x[2]};
      xp[i] += 1e-6;
      xm[i] -= 1e-6;
      EXPECT_NEAR(g[i], (model.Value(xp) - model.Value(xm)) / 2e-6, 1e-7);
      EXPECT_NEAR(g[i], from_slopes[i], 1e-12);
      EXPECT_NEAR(g[i], g_auto[i], 1e-12);
    }
  }
}

TEST(ValueModel, SameSeedSameDraw) {
  const ValueModel a = RandomModel(OriginConstraint::kValue, Activation::kSwish, 2, 9);
  const ValueModel b = RandomModel(OriginConstraint::kValue, Activation::kSwish, 2, 9);
  const ValueModel c = RandomModel(OriginConstraint::kValue, Activation::kSwish, 2, 10);
  EXPECT_EQ(a.weights(), b.weights());
  EXPECT_EQ(a.biases(), b.biases());
  EXPECT_NE(a.weights(), c.weights());
}

// Weights are drawn in [-a, a] / half width and biases in [-b, b].
TEST(ValueModel, DrawScales) {
  ValueModelOptions options;
  options.num_hidden = 500;
  options.weight_scale = 0.5;
  options.bias_scale = 2.0;
  const ValueModel model(options, Eigen::Vector2d(1.0, 4.0));
  EXPECT_LE(model.weights().col(0).cwiseAbs().maxCoeff(), 0.5);
  EXPECT_GT(model.weights().col(0).cwiseAbs().maxCoeff(), 0.45);
  EXPECT_LE(model.weights().col(1).cwiseAbs().maxCoeff(), 0.125);
  EXPECT_LE(model.biases().cwiseAbs().maxCoeff(), 2.0);
  EXPECT_GT(model.biases().cwiseAbs().maxCoeff(), 1.8);
}

TEST(ValueModel, OptionsValidation) {
  ValueModelOptions options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error));
  options.num_hidden = 0;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("num_hidden"), std::string::npos);
  options = ValueModelOptions();
  options.slope = std::nan("");
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("slope"), std::string::npos);
}

}  // namespace
}  // namespace xtfc
