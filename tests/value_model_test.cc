#include "xtfc/value_model.h"

#include <limits>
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

// The rounding bound covers what two evaluation orders of V actually differ by, and grows with
// the weights: with beta scaled by 1e12 (a fit whose weights cancel) V is noise far above 1e-16.
TEST(ValueModel, RoundingScaleBoundsTheRounding) {
  ValueModel model = RandomModel(OriginConstraint::kValueGradientHessian, Activation::kSwish);
  const double x[3] = {0.3, -0.2, 0.1};
  const double eps = std::numeric_limits<double>::epsilon();
  EXPECT_GE(model.RoundingScale(x), std::abs(model.Value(x)));
  const double small = model.RoundingScale(x);
  *model.mutable_beta() *= 1e12;
  EXPECT_NEAR(model.RoundingScale(x), 1e12 * small, 1e-6 * 1e12 * small);
  // V in another order: each feature's terms summed over the neurons first.
  double by_terms = 0;
  Eigen::VectorXd phi(model.num_hidden());
  model.Features(x, phi.data());
  for (int j = model.num_hidden() - 1; j >= 0; --j) by_terms += model.beta()[j] * phi[j];
  EXPECT_LE(std::abs(by_terms - model.Value(x)), eps * model.RoundingScale(x));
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

// Neurons and scale left at 0 follow the dimension: the model records what it drew with, and
// an explicit choice is kept.
TEST(ValueModel, SizeAndScaleFollowTheDimension) {
  for (int n : {1, 2, 3, 4, 5, 6, 8, 12}) {
    ValueModelOptions options;
    const ValueModel model(options, Eigen::VectorXd::Ones(n));
    EXPECT_EQ(model.num_hidden(), DefaultNumHidden(n)) << n;
    EXPECT_EQ(model.options().weight_scale, DefaultWeightScale(n)) << n;
    EXPECT_LE(model.weights().cwiseAbs().maxCoeff(), DefaultWeightScale(n)) << n;
    EXPECT_GT(model.weights().cwiseAbs().maxCoeff(), 0.9 * DefaultWeightScale(n)) << n;
  }
  // Non-increasing in n for the scale, non-decreasing for the sizes.
  for (int n = 1; n < 12; ++n) {
    EXPECT_GE(DefaultWeightScale(n), DefaultWeightScale(n + 1)) << n;
    EXPECT_LE(DefaultNumHidden(n), DefaultNumHidden(n + 1)) << n;
  }
  EXPECT_EQ(DefaultNumHidden(2), 100);
  EXPECT_EQ(DefaultWeightScale(2), 0.5);
  ValueModelOptions options;
  options.num_hidden = 7;
  options.weight_scale = 2;
  const ValueModel model(options, Eigen::VectorXd::Ones(6));
  EXPECT_EQ(model.num_hidden(), 7);
  EXPECT_EQ(model.options().weight_scale, 2);
}

TEST(ValueModel, OptionsValidation) {
  ValueModelOptions options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error));
  options.num_hidden = -1;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("num_hidden"), std::string::npos);
  options = ValueModelOptions();
  options.weight_scale = -0.5;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("weight_scale"), std::string::npos);
  options = ValueModelOptions();
  options.slope = std::nan("");
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("slope"), std::string::npos);
}

// The Hessian constraint: V(0) = 0, grad V(0) = 0 and d2V/dx2(0) = 2 P for every beta (Jets of
// Jets give the Hessian exactly), and Features/FeatureSlopes/Value/Gradient still describe one
// function, now V = x^T P x + phi . beta.
TEST(ValueModel, HessianConstraintPinsTheOriginHessian) {
  for (Activation a : {Activation::kSwish, Activation::kTanh}) {
    ValueModel model = RandomModel(OriginConstraint::kValueGradientHessian, a);
    Eigen::Matrix3d p;
    p << 2, 0.3, -0.1, 0.3, 1, 0.2, -0.1, 0.2, 0.5;
    model.set_quadratic(p);
    const double zero[3] = {0, 0, 0};
    EXPECT_EQ(model.Value(zero), 0.0);
    using Jet = ceres::Jet<double, 3>;
    Jet x[3], g[3];
    for (int i = 0; i < 3; ++i) x[i] = Jet(0.0, i);
    model.Gradient(x, g);
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(g[i].a, 0.0, 1e-15);
      for (int k = 0; k < 3; ++k) EXPECT_NEAR(g[i].v[k], 2 * p(i, k), 1e-12) << i << k;
    }
    const double y[3] = {0.3, -0.7, 0.45};
    Eigen::VectorXd phi(model.num_hidden()), d(model.num_hidden());
    model.Features(y, phi.data());
    model.FeatureSlopes(y, d.data());
    const Eigen::Map<const Eigen::Vector3d> state(y);
    EXPECT_NEAR(phi.dot(model.beta()) + state.dot(p * state), model.Value(y), 1e-13);
    double gy[3], quadratic[3], g_auto[3];
    model.Gradient(y, gy);
    model.QuadraticGradient(y, quadratic);
    model.GradientByAutoDiff<3>(y, model.beta().data(), g_auto);
    const Eigen::Vector3d from_slopes = model.weights().transpose() * d.cwiseProduct(model.beta());
    for (int i = 0; i < 3; ++i) {
      double yp[3] = {y[0], y[1], y[2]}, ym[3] = {y[0], y[1], y[2]};
      yp[i] += 1e-6;
      ym[i] -= 1e-6;
      EXPECT_NEAR(gy[i], (model.Value(yp) - model.Value(ym)) / 2e-6, 1e-7);
      EXPECT_NEAR(gy[i], from_slopes[i] + quadratic[i], 1e-12);
      EXPECT_NEAR(gy[i], g_auto[i], 1e-12);
    }
  }
}

// sigma'' against central differences of sigma', for both activations.
TEST(Activation, SecondDerivative) {
  for (Activation a : {Activation::kSwish, Activation::kTanh}) {
    for (double z : {-3.0, -0.4, 0.0, 0.7, 2.5}) {
      const double h = 1e-6;
      const double numeric =
          (ActivationDerivative(a, 1.3, z + h) - ActivationDerivative(a, 1.3, z - h)) / (2 * h);
      EXPECT_NEAR(ActivationSecondDerivative(a, 1.3, z), numeric, 1e-8) << z;
    }
  }
}
}  // namespace
}  // namespace xtfc
