#include "xtfc/activation.h"

#include <cmath>

#include "ceres/jet.h"
#include "gtest/gtest.h"

namespace xtfc {
namespace {

TEST(Activation, SwishByHand) {
  // swish(z) = z / (1 + exp(-s z)); at z = 0 it is 0 with slope 1/2.
  EXPECT_DOUBLE_EQ(ActivationValue(Activation::kSwish, 1.0, 0.0), 0.0);
  EXPECT_DOUBLE_EQ(ActivationDerivative(Activation::kSwish, 1.0, 0.0), 0.5);
  EXPECT_NEAR(ActivationValue(Activation::kSwish, 2.0, 1.0), 1.0 / (1.0 + std::exp(-2.0)), 1e-15);
  EXPECT_NEAR(ActivationValue(Activation::kTanh, 2.0, 0.3), std::tanh(0.6), 1e-15);
}

// The closed-form derivative (structured path) agrees with Jets through the value (autodiff
// path) to rounding: both are exact formulas, so 1e-14 covers a few ulps.
TEST(Activation, DerivativeMatchesJets) {
  using Jet = ceres::Jet<double, 1>;
  for (Activation a : {Activation::kSwish, Activation::kTanh}) {
    for (double s : {0.5, 1.0, 3.0}) {
      for (double z = -4; z <= 4; z += 0.37) {
        const Jet y = ActivationValue(a, s, Jet(z, 0));
        EXPECT_NEAR(ActivationDerivative(a, s, z), y.v[0], 1e-14) << z;
        // Second derivative by Jets through the derivative against central differences: h = 1e-5
        // leaves an O(h^2) truncation ~1e-10 plus rounding ~1e-11.
        const Jet dy = ActivationDerivative(a, s, Jet(z, 0));
        const double h = 1e-5;
        const double fd =
            (ActivationDerivative(a, s, z + h) - ActivationDerivative(a, s, z - h)) / (2 * h);
        EXPECT_NEAR(dy.v[0], fd, 1e-8) << z;
      }
    }
  }
}

TEST(Activation, Strings) {
  Activation a;
  EXPECT_TRUE(StringToActivation("TANH", &a));
  EXPECT_EQ(a, Activation::kTanh);
  EXPECT_TRUE(StringToActivation("swish", &a));
  EXPECT_EQ(a, Activation::kSwish);
  EXPECT_FALSE(StringToActivation("relu", &a));
  EXPECT_STREQ(ActivationToString(Activation::kTanh), "tanh");
}

}  // namespace
}  // namespace xtfc
