#include "xtfc/control.h"

#include <cmath>
#include <limits>

#include "ceres/jet.h"
#include "gtest/gtest.h"

namespace xtfc {
namespace {

using Law2 = ControlLaw<2>;

// min over a fine grid of p . u + g(u) in the box, one control at a time (the problem is
// separable for diagonal R).
double BruteForceMinimizer(const ControlLaw<1>& law, double p, double lo, double hi) {
  double best_u = lo;
  double best = std::numeric_limits<double>::infinity();
  const int steps = 200000;
  for (int i = 0; i <= steps; ++i) {
    const double u = lo + (hi - lo) * i / steps;
    if (std::abs(u) >= law.limits().upper[0] && law.limits().type == ControlLimitType::kTanh) {
      continue;
    }
    const double h = p * u + law.Cost(&u);
    if (h < best) {
      best = h;
      best_u = u;
    }
  }
  return best_u;
}

TEST(ControlLaw, UnconstrainedIsMinusHalfRInverse) {
  Eigen::Matrix2d r;
  r << 2.0, 0.5, 0.5, 1.0;
  const Law2 law(r, ControlLimits<2>());
  const double p[2] = {1.0, -3.0};
  double u[2];
  law.Minimize(p, u);
  const Eigen::Vector2d expected = -0.5 * r.inverse() * Eigen::Vector2d(p[0], p[1]);
  EXPECT_NEAR(u[0], expected[0], 1e-15);
  EXPECT_NEAR(u[1], expected[1], 1e-15);
  // g(u) = u^T R u.
  EXPECT_NEAR(law.Cost(u), expected.dot(r * expected), 1e-14);
}

// The clamp is the exact box minimiser, asymmetric bounds included (where the paper's gamma
// offset would be wrong). Grid spacing (hi - lo) / 2e5 bounds the brute force's error.
TEST(ControlLaw, ClipMatchesBruteForceOnAsymmetricBox) {
  ControlLimits<1> limits;
  limits.type = ControlLimitType::kClip;
  limits.lower[0] = -0.3;
  limits.upper[0] = 1.2;
  const ControlLaw<1> law(Eigen::Matrix<double, 1, 1>::Constant(0.7), limits);
  for (double p = -5; p <= 5; p += 0.23) {
    double u;
    law.Minimize(&p, &u);
    EXPECT_GE(u, -0.3);
    EXPECT_LE(u, 1.2);
    EXPECT_NEAR(u, BruteForceMinimizer(law, p, -0.3, 1.2), 2e-5) << p;
  }
}

TEST(ControlLaw, TanhMatchesBruteForce) {
  ControlLimits<1> limits;
  limits.type = ControlLimitType::kTanh;
  limits.lower[0] = -0.5;
  limits.upper[0] = 0.5;
  const ControlLaw<1> law(Eigen::Matrix<double, 1, 1>::Constant(1.3), limits);
  for (double p = -6; p <= 6; p += 0.31) {
    double u;
    law.Minimize(&p, &u);
    EXPECT_LT(std::abs(u), 0.5);
    EXPECT_NEAR(u, BruteForceMinimizer(law, p, -0.5, 0.5), 2e-5) << p;
  }
}

// g(u) for the tanh limit against the trapezoidal rule of its integral 2 R ubar atanh(v / ubar).
TEST(ControlLaw, TanhCostIsTheIntegral) {
  ControlLimits<1> limits;
  limits.type = ControlLimitType::kTanh;
  limits.lower[0] = -2.0;
  limits.upper[0] = 2.0;
  const double r = 0.8;
  const ControlLaw<1> law(Eigen::Matrix<double, 1, 1>::Constant(r), limits);
  for (double u : {-1.9, -0.7, 0.0, 0.4, 1.5}) {
    const int steps = 100000;
    double integral = 0;
    for (int i = 0; i < steps; ++i) {
      const double v0 = u * i / steps;
      const double v1 = u * (i + 1) / steps;
      integral += 0.5 * (v1 - v0) * (std::atanh(v0 / 2.0) + std::atanh(v1 / 2.0));
    }
    // Trapezoid error ~ (u / steps)^2 * max|f''|, far below 1e-8 here.
    EXPECT_NEAR(law.Cost(&u), 2 * r * 2.0 * integral, 1e-8) << u;
  }
}

TEST(ControlLaw, Strings) {
  ControlLimitType t;
  EXPECT_TRUE(StringToControlLimitType("Clip", &t));
  EXPECT_EQ(t, ControlLimitType::kClip);
  EXPECT_FALSE(StringToControlLimitType("box", &t));
}

// Saturated in floating point (tanh(p) == 1), the tanh limit's cost is its finite limit
// R ubar^2 2 log 2, not inf - inf; and it is continuous across its series branch at 1e-2.
TEST(ControlLaw, TanhCostIsFiniteOnTheBound) {
  ControlLimits<1> limits;
  limits.type = ControlLimitType::kTanh;
  limits.lower[0] = -1;
  limits.upper[0] = 1;
  const ControlLaw<1> law(Eigen::Matrix<double, 1, 1>::Identity(), limits);
  double u = 0;
  const double p = 80;  // u* = -tanh(40), which is -1 in double precision
  law.Minimize(&p, &u);
  ASSERT_EQ(u, -1.0);
  EXPECT_NEAR(law.Cost(&u), 2 * std::log(2.0), 1e-15);
  const double below = 1e-2 - 1e-13, above = 1e-2 + 1e-13;
  EXPECT_NEAR(law.Cost(&below), law.Cost(&above), 1e-14);
  using Jet = ceres::Jet<double, 1>;
  const Jet saturated(1.0, 0);
  EXPECT_TRUE(ceres::isfinite(law.Cost(&saturated)));
}
}  // namespace
}  // namespace xtfc
