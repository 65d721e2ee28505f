// The problems every generic test runs over, and helpers shared by the tests.
#ifndef XTFC_TESTS_TEST_PROBLEMS_H_
#define XTFC_TESTS_TEST_PROBLEMS_H_

#include <random>

#include "gtest/gtest.h"
#include "problems/attitude.h"
#include "problems/chain.h"
#include "problems/detumbling.h"
#include "problems/double_integrator.h"
#include "problems/exact_family.h"
#include "problems/nonlinear.h"
#include "problems/pendulum.h"
#include "xtfc/xtfc.h"

namespace xtfc::testing {

using AllProblems = ::testing::Types<DoubleIntegrator, Nonlinear, Pendulum, Detumbling, Attitude,
                                     ExactFamily6, Chain<2>, Chain<5>>;

// A problem with a non-quadratic exact value, built backwards: choose V*(x) = y + y^2 / 4 with
// y = x^T S x, B and R = 1; the drift A(x) = (K - c I) grad V* (K skew, so grad V* . K grad V*
// = 0) and r(x) = c |grad V*|^2 + (B^T grad V*)^2 / 4 >= 0 then make the HJB hold exactly:
// grad V* . A + r - (B^T grad V*)^2 / 4 = -c |grad V*|^2 + r - (B^T grad V*)^2 / 4 = 0. The
// closed loop is stabilising (dV*/dt = -c |grad V*|^2 - (B^T grad V*)^2 / 2 < 0), so V* is the
// value function, and its Hessian at 0 is 2 S: the Riccati solution.
struct QuarticValue {
  static constexpr int kNumStates = 2;
  static constexpr int kNumControls = 1;
  Eigen::Matrix2d s = (Eigen::Matrix2d() << 1.0, 0.3, 0.3, 0.6).finished();
  Eigen::Matrix2d k = (Eigen::Matrix2d() << 0.0, 0.7, -0.7, 0.0).finished();
  Eigen::Vector2d b = Eigen::Vector2d(0.4, 1.0);
  double c = 0.5;
  Eigen::Matrix<double, 1, 1> control_weight = Eigen::Matrix<double, 1, 1>::Identity();
  Box<2> domain;

  template <typename T>
  void Gradient(const T* x, T* g) const {
    const T sx0 = s(0, 0) * x[0] + s(0, 1) * x[1];
    const T sx1 = s(1, 0) * x[0] + s(1, 1) * x[1];
    const T y = x[0] * sx0 + x[1] * sx1;
    g[0] = 2.0 * sx0 * (1.0 + 0.5 * y);
    g[1] = 2.0 * sx1 * (1.0 + 0.5 * y);
  }
  template <typename T>
  void Drift(const T* x, T* a) const {
    T g[2];
    Gradient(x, g);
    a[0] = k(0, 1) * g[1] - c * g[0];
    a[1] = k(1, 0) * g[0] - c * g[1];
  }
  template <typename T>
  void InputMatrix(const T* /*x*/, T* out) const {
    out[0] = T(b[0]);
    out[1] = T(b[1]);
  }
  template <typename T>
  T StateCost(const T* x) const {
    T g[2];
    Gradient(x, g);
    const T p = b[0] * g[0] + b[1] * g[1];
    return c * (g[0] * g[0] + g[1] * g[1]) + 0.25 * p * p;
  }
  bool ExactValue(const double* x, double* v) const {
    const double y = x[0] * (s(0, 0) * x[0] + s(0, 1) * x[1]) + x[1] * (s(1, 0) * x[0] + s(1, 1) * x[1]);
    *v = y + 0.25 * y * y;
    return true;
  }
};

// A small model with random beta (the residual tests need no trained model).
template <typename Problem>
ValueModel RandomModel(const Problem& problem, int num_hidden, uint64_t seed) {
  ValueModelOptions options;
  options.num_hidden = num_hidden;
  // Features that vary over the box, whatever the dimension's default scale, for the
  // derivative checks.
  options.weight_scale = 0.5;
  // The Hessian constraint's features are O(|x|^3) at the origin, below the resolution of the
  // numerical Jacobians these models are checked with; value_model_test covers it.
  options.origin_constraint = OriginConstraint::kValueAndGradient;
  options.seed = seed;
  ValueModel model(options, internal::InputScale(problem.domain.lower, problem.domain.upper));
  std::mt19937_64 engine(seed + 1);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int j = 0; j < num_hidden; ++j) (*model.mutable_beta())[j] = normal(engine);
  return model;
}

// A model whose V is exactly s x^T P x: the LQR value scaled by s (beta = 0).
template <typename Problem>
ValueModel ScaledLqrValue(const Problem& problem, double s) {
  ValueModel model(ValueModelOptions(), Eigen::VectorXd::Ones(Problem::kNumStates));
  const Linearization lin = Linearize(problem);
  model.set_quadratic(s * SolveLqr(lin.a, lin.b, lin.q, lin.r).p);
  return model;
}

template <typename Problem>
PointMatrix RandomPoints(const Problem& problem, int count, uint64_t seed) {
  return SamplePoints(Sampling::kUniform, problem.domain.lower, problem.domain.upper, count, seed);
}

}  // namespace xtfc::testing

#endif  // XTFC_TESTS_TEST_PROBLEMS_H_
