// The problems every generic test runs over, and helpers shared by the tests.
#ifndef XTFC_TESTS_TEST_PROBLEMS_H_
#define XTFC_TESTS_TEST_PROBLEMS_H_

#include <random>

#include "gtest/gtest.h"
#include "problems/detumbling.h"
#include "problems/double_integrator.h"
#include "problems/nonlinear.h"
#include "problems/pendulum.h"
#include "xtfc/xtfc.h"

namespace xtfc::testing {

using AllProblems = ::testing::Types<DoubleIntegrator, Nonlinear, Pendulum, Detumbling>;

// A small model with random beta (the residual tests need no trained model).
template <typename Problem>
ValueModel RandomModel(const Problem& problem, int num_hidden, uint64_t seed) {
  ValueModelOptions options;
  options.num_hidden = num_hidden;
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

template <typename Problem>
PointMatrix RandomPoints(const Problem& problem, int count, uint64_t seed) {
  return SamplePoints(Sampling::kUniform, problem.domain.lower, problem.domain.upper, count, seed);
}

}  // namespace xtfc::testing

#endif  // XTFC_TESTS_TEST_PROBLEMS_H_
