// The one-pass evaluation (FoldedValue, Policy::Evaluate and EvaluateBatch) against the model's
// own V, gradient and control, for every origin constraint, both activations and every limit.
#include "xtfc/policy.h"

#include <cmath>
#include <limits>

#include "src/inline_exp.h"
#include "tests/test_problems.h"

namespace xtfc {
namespace {

// Rounding of a different summation order over N terms of size |beta| ~ 1.
constexpr double kRounding = 1e-12;

template <typename Problem>
void ExpectOnePassAgrees(const Problem& problem, const ValueModelOptions& base) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  ValueModelOptions options = base;
  ValueModel model(options, internal::InputScale(problem.domain.lower, problem.domain.upper));
  std::mt19937_64 engine(options.seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int j = 0; j < model.num_hidden(); ++j) (*model.mutable_beta())[j] = normal(engine);
  Eigen::MatrixXd p = Eigen::MatrixXd::Random(n, n);
  model.set_quadratic(p * p.transpose());
  const Policy<Problem> policy(problem, model);
  // Outside the box too: deployment evaluates wherever the state is.
  const PointMatrix points =
      testing::RandomPoints(problem, 200, 7) * 1.5;
  double scale = 1;
  for (int s = 0; s < points.rows(); ++s) scale = std::max(scale, std::abs(model.Value(points.row(s).data())));
  Eigen::MatrixXd states = points.transpose();
  Eigen::VectorXd values;
  Eigen::MatrixXd controls, gradients;
  policy.EvaluateBatch(states, &values, &controls, &gradients);
  for (int s = 0; s < points.rows(); ++s) {
    const double* x = points.row(s).data();
    double vx[n], u[m], vx1[n], u1[m];
    model.Gradient(x, vx);
    policy.Control(x, u);
    const double v1 = policy.Evaluate(x, u1, vx1);
    EXPECT_NEAR(v1, model.Value(x), kRounding * scale);
    EXPECT_NEAR(values[s], model.Value(x), kRounding * scale);
    for (int i = 0; i < n; ++i) {
      EXPECT_NEAR(vx1[i], vx[i], kRounding * scale * 10);
      EXPECT_NEAR(gradients(i, s), vx[i], kRounding * scale * 10);
    }
    for (int k = 0; k < m; ++k) {
      EXPECT_NEAR(u1[k], u[k], kRounding * scale * 10);
      EXPECT_NEAR(controls(k, s), u[k], kRounding * scale * 10);
    }
  }
  // Without a gradient output, the same value.
  const double* x = points.row(0).data();
  EXPECT_EQ(FoldedValue(model).Evaluate(x, nullptr), policy.Evaluate(x, controls.col(0).data()));
}

TEST(Policy, OnePassAgreesForEveryConstraintAndActivation) {
  for (OriginConstraint c : {OriginConstraint::kValue, OriginConstraint::kValueAndGradient,
                             OriginConstraint::kValueGradientHessian}) {
    for (Activation a : {Activation::kSwish, Activation::kTanh}) {
      ValueModelOptions options;
      options.num_hidden = 150;  // blocks of 64: two full and a partial one
      options.origin_constraint = c;
      options.activation = a;
      options.slope = 1.3;
      SCOPED_TRACE(std::string(OriginConstraintToString(c)) + " " + ActivationToString(a));
      ExpectOnePassAgrees(DoubleIntegrator(), options);
      ExpectOnePassAgrees(Detumbling(), options);
    }
  }
}

TEST(Policy, OnePassAgreesUnderEveryLimit) {
  ValueModelOptions options;
  options.num_hidden = 64;
  Pendulum pendulum;  // clipped
  ExpectOnePassAgrees(pendulum, options);
  pendulum.control_limits.type = ControlLimitType::kTanh;
  ExpectOnePassAgrees(pendulum, options);
  Nonlinear nonlinear;  // state-dependent B
  nonlinear.control_limits.type = ControlLimitType::kClip;
  nonlinear.control_limits.lower << -0.3;
  nonlinear.control_limits.upper << 0.5;
  ExpectOnePassAgrees(nonlinear, options);
}

TEST(Policy, BatchThreadsDoNotChangeResults) {
  const Detumbling problem;
  const ValueModel model = testing::RandomModel(problem, 200, 3);
  const Policy<Detumbling> policy(problem, model);
  const Eigen::MatrixXd states = testing::RandomPoints(problem, 3000, 9).transpose();
  Eigen::VectorXd v1, v3;
  Eigen::MatrixXd u1, u3;
  policy.EvaluateBatch(states, &v1, &u1, nullptr, 1);
  policy.EvaluateBatch(states, &v3, &u3, nullptr, 3);
  EXPECT_EQ(v1, v3);
  EXPECT_EQ(u1, u3);
  // An empty batch is fine.
  policy.EvaluateBatch(Eigen::MatrixXd(3, 0), &v1, &u1);
  EXPECT_EQ(v1.size(), 0);
  EXPECT_EQ(u1.cols(), 0);
}

// The one-state pass computes exp itself: within a few ulps of std::exp over its whole range.
TEST(InlineExp, WithinUlpsOfStdExp) {
  const double limit = internal::InlineExp<double>::kLimit;
  double worst = 0;
  for (int k = 0; k <= 200000; ++k) {
    const double a = -limit + 2 * limit * k / 200000.0;
    worst = std::max(worst, std::abs(internal::ExpInRange(a) / std::exp(a) - 1));
  }
  EXPECT_LT(worst, 4 * std::numeric_limits<double>::epsilon());
  EXPECT_EQ(internal::ExpInRange(0), 1.0);
}

// Far outside the box the pre-activations leave exp's range and are clamped, which must not
// show: sigma saturates long before. A NaN state gives a NaN value.
TEST(Policy, OnePassSaturatesFarAway) {
  for (Activation a : {Activation::kSwish, Activation::kTanh}) {
    const Detumbling problem;
    ValueModelOptions options;
    options.num_hidden = 100;
    options.activation = a;
    ValueModel model(options, internal::InputScale(problem.domain.lower, problem.domain.upper));
    std::mt19937_64 engine(4);
    std::normal_distribution<double> normal(0.0, 1.0);
    for (int j = 0; j < model.num_hidden(); ++j) (*model.mutable_beta())[j] = normal(engine);
    const FoldedValue folded(model);
    const PointMatrix points = testing::RandomPoints(problem, 50, 8);
    for (double far : {1e2, 1e4, 1e8}) {
      for (int s = 0; s < points.rows(); ++s) {
        const Eigen::Vector3d x = points.row(s).transpose() * far;
        double vx[3], vx_model[3];
        const double v = folded.Evaluate(x.data(), vx);
        const double expected = model.Value(x.data());
        model.Gradient(x.data(), vx_model);
        const double scale = std::max(1.0, std::abs(expected));
        EXPECT_NEAR(v, expected, kRounding * scale) << far;
        for (int i = 0; i < 3; ++i) EXPECT_NEAR(vx[i], vx_model[i], kRounding * scale) << far;
      }
    }
    const double nan[3] = {std::nan(""), 0, 0};
    EXPECT_TRUE(std::isnan(folded.Evaluate(nan, nullptr)));
  }
}

}  // namespace
}  // namespace xtfc
