// The spline basis (spline_grid.h, ValueModelOptions::basis): the grid's splines, the value
// model's invariants on it, its two Jacobians, its solve against closed forms and the verifier,
// and its saved models.
#include "xtfc/spline_grid.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <vector>

#include "ceres/jet.h"
#include "nlohmann/json.hpp"
#include "tests/test_problems.h"

namespace xtfc {
namespace {

SplineGrid SmallGrid() {
  return SplineGrid(Eigen::Vector2d(-1.0, -2.0), Eigen::Vector2d(1.5, 2.0), Eigen::Vector2i(5, 7));
}

// A spline model on SmallGrid with random coefficients and P.
ValueModel RandomSplineModel(uint64_t seed = 3) {
  ValueModelOptions options;
  options.basis = Basis::kSpline;
  ValueModel model(options, SmallGrid());
  std::mt19937_64 engine(seed);
  std::normal_distribution<double> normal;
  for (int k = 0; k < model.num_hidden(); ++k) (*model.mutable_beta())[k] = normal(engine);
  Eigen::Matrix2d p;
  p << 2.0, 0.3, 0.3, 1.0;
  model.set_quadratic(p);
  return model;
}

// beta with its origin coefficients moved onto the origin constraint's null space, where the
// solve keeps them.
void ProjectOntoOriginNullSpace(const internal::SplineBlocks& layout, Eigen::VectorXd* beta) {
  Eigen::VectorXd b(layout.origin.size());
  for (size_t k = 0; k < layout.origin.size(); ++k) b[k] = (*beta)[layout.origin[k]];
  b = layout.null_space * (layout.null_space.transpose() * b);
  for (size_t k = 0; k < layout.origin.size(); ++k) (*beta)[layout.origin[k]] = b[k];
}

// The splines sum to one with zero gradient everywhere, also outside the box, where the boundary
// cell's polynomials go on; and a point touches 4^n of them.
TEST(SplineGrid, PartitionOfUnity) {
  const SplineGrid grid = SmallGrid();
  EXPECT_EQ(grid.num_coefficients(), 8 * 10);
  for (const Eigen::Vector2d x : {Eigen::Vector2d(0.1, 0.2), Eigen::Vector2d(-1.0, 2.0),
                                  Eigen::Vector2d(1.49, -1.99), Eigen::Vector2d(2.5, -3.0)}) {
    double sum = 0, gx = 0, gy = 0;
    int count = 0;
    grid.ForEachLocal(x.data(), x.data(), [&](int index, double v, const double* g) {
      EXPECT_GE(index, 0);
      EXPECT_LT(index, grid.num_coefficients());
      sum += v;
      gx += g[0];
      gy += g[1];
      ++count;
    });
    EXPECT_EQ(count, 16);
    EXPECT_NEAR(sum, 1.0, 1e-14) << x.transpose();
    EXPECT_NEAR(gx, 0.0, 1e-12);
    EXPECT_NEAR(gy, 0.0, 1e-12);
  }
}

// V is twice continuously differentiable across a cell boundary, and its gradient is V's
// derivative (Jets) and the sum of the sparse features' gradients.
TEST(SplineModel, SmoothAndConsistent) {
  const ValueModel model = RandomSplineModel();
  // x = -0.5 is a breakpoint of the first axis (cell width 0.5).
  const double eps = 1e-7;
  const double left[2] = {-0.5 - eps, 0.3}, right[2] = {-0.5 + eps, 0.3};
  double gl[2], gr[2];
  model.Gradient(left, gl);
  model.Gradient(right, gr);
  EXPECT_NEAR(model.Value(left), model.Value(right), 1e-5);
  EXPECT_NEAR(gl[0], gr[0], 1e-5);
  EXPECT_NEAR(gl[1], gr[1], 1e-5);
  using Jet = ceres::Jet<double, 2>;
  for (const Eigen::Vector2d x : {Eigen::Vector2d(0.37, -1.1), Eigen::Vector2d(1.9, 2.4)}) {
    const Jet xj[2] = {Jet(x[0], 0), Jet(x[1], 1)};
    const Jet v = model.Value(xj);
    double g[2];
    model.Gradient(x.data(), g);
    EXPECT_NEAR(v.a, model.Value(x.data()), 1e-13);
    EXPECT_NEAR(v.v[0], g[0], 1e-11);
    EXPECT_NEAR(v.v[1], g[1], 1e-11);
    std::vector<int> indices;
    std::vector<double> values, gradients;
    model.SparseFeatures(x.data(), &indices, &values, &gradients);
    double sv = x.dot(model.quadratic() * x);
    Eigen::Vector2d sg = 2 * model.quadratic() * x;
    for (size_t k = 0; k < indices.size(); ++k) {
      sv += model.beta()[indices[k]] * values[k];
      sg += model.beta()[indices[k]] * Eigen::Vector2d(gradients[2 * k], gradients[2 * k + 1]);
    }
    EXPECT_NEAR(sv, model.Value(x.data()), 1e-12);
    EXPECT_NEAR(sg[0], g[0], 1e-11);
    EXPECT_NEAR(sg[1], g[1], 1e-11);
    // The dense features are the sparse ones.
    Eigen::VectorXd phi(model.num_hidden());
    model.Features(x.data(), phi.data());
    EXPECT_NEAR(x.dot(model.quadratic() * x) + phi.dot(model.beta()), model.Value(x.data()),
                1e-12);
    EXPECT_GE(model.RoundingScale(x.data()), std::abs(model.Value(x.data())));
  }
}

// The constrained expression holds for any coefficients: V(0) = 0, grad V(0) = 0 and the
// Hessian at 0 is 2 P (V - x^T P x is O(|x|^3)).
TEST(SplineModel, OriginConstraint) {
  const ValueModel model = RandomSplineModel();
  const double zero[2] = {0, 0};
  EXPECT_NEAR(model.Value(zero), 0.0, 1e-14);
  double g[2];
  model.Gradient(zero, g);
  EXPECT_NEAR(g[0], 0.0, 1e-13);
  EXPECT_NEAR(g[1], 0.0, 1e-13);
  for (double t : {1e-2, 1e-3}) {
    const Eigen::Vector2d x(0.6 * t, -0.8 * t);
    const double cubic = std::abs(model.Value(x.data()) - x.dot(model.quadratic() * x));
    EXPECT_LE(cubic, 100 * t * t * t) << t;
  }
}

// The solve's blocks: each coefficient in one block, the blocks contiguous and in order in the
// places, block 0 the origin's 4^n, the others runs along the last axis.
TEST(SplineBlocks, PartitionTheCoefficients) {
  const SplineGrid grid(Eigen::Vector3d(-1.0, -0.7, -2.0), Eigen::Vector3d(1.0, 1.3, 1.0),
                        Eigen::Vector3i(5, 6, 9));
  const internal::SplineBlocks layout = internal::MakeSplineBlocks(grid, internal::kSplineRun);
  const int count = grid.num_coefficients();
  ASSERT_EQ(layout.origin.size(), 64u);
  EXPECT_EQ(layout.size[0], 64);
  EXPECT_EQ(layout.constraint.rows(), 10);
  EXPECT_EQ(layout.null_space.cols(), 54);
  EXPECT_LT((layout.null_space.transpose() * layout.null_space -
             Eigen::MatrixXd::Identity(54, 54)).norm(), 1e-12);
  EXPECT_LT((layout.constraint * layout.null_space).norm(), 1e-12 * layout.constraint.norm());
  std::vector<int> seen(count, 0);
  for (int c = 0; c < count; ++c) {
    const int b = layout.block[c];
    ASSERT_GE(b, 0);
    ASSERT_LT(b, static_cast<int>(layout.start.size()));
    EXPECT_GE(layout.place[c], layout.start[b]);
    EXPECT_LT(layout.place[c], layout.start[b] + layout.size[b]);
    ++seen[layout.place[c]];
    EXPECT_EQ(b == 0, std::find(layout.origin.begin(), layout.origin.end(), c) !=
                          layout.origin.end());
    EXPECT_LE(layout.size[b], b == 0 ? 64 : internal::kSplineRun);
  }
  for (int place : seen) EXPECT_EQ(place, 1);
  for (size_t b = 1; b < layout.start.size(); ++b) {
    EXPECT_EQ(layout.start[b], layout.start[b - 1] + layout.size[b - 1]);
  }
  // A point's row: at most two runs per line of its cell, and the origin's block.
  const Eigen::Vector3d x(0.33, 1.2, -1.9);
  std::vector<int> indices;
  grid.ForEachLocal(x.data(), x.data(), [&](int index, double, const double*) {
    indices.push_back(index);
  });
  internal::SplineRow row;
  row.Locate(layout, indices);
  EXPECT_LE(row.blocks.size(), 2u * 16u);
  EXPECT_GE(row.blocks.size(), 16u);
  for (size_t k = 0; k < indices.size(); ++k) {
    EXPECT_EQ(layout.start[row.blocks[row.slot[k]]] + row.offset[k], layout.place[indices[k]]);
  }
}

// On the null space the Taylor terms vanish: V = x^T P x + S with the local splines alone, which
// is what the solve's residuals compute. Off it they do not, and a start there is projected.
TEST(SplineBlocks, OnTheNullSpaceVIsTheLocalSum) {
  ValueModel model = RandomSplineModel();
  const internal::SplineBlocks layout =
      internal::MakeSplineBlocks(model.grid(), internal::kSplineRun);
  EXPECT_FALSE(internal::OnOriginNullSpace(layout, model.beta()));
  ProjectOntoOriginNullSpace(layout, model.mutable_beta());
  EXPECT_TRUE(internal::OnOriginNullSpace(layout, model.beta()));
  for (const Eigen::Vector2d x : {Eigen::Vector2d(0.02, -0.05), Eigen::Vector2d(1.2, 1.7),
                                  Eigen::Vector2d(-0.8, 0.3), Eigen::Vector2d(2.0, -2.5)}) {
    double local = x.dot(model.quadratic() * x), gradient[2];
    model.QuadraticGradient(x.data(), gradient);
    model.grid().ForEachLocal(x.data(), x.data(), [&](int index, double v, const double* g) {
      local += model.beta()[index] * v;
      for (int i = 0; i < 2; ++i) gradient[i] += model.beta()[index] * g[i];
    });
    double vx[2];
    model.Gradient(x.data(), vx);
    EXPECT_NEAR(model.Value(x.data()), local, 1e-12 * (1 + std::abs(local))) << x.transpose();
    for (int i = 0; i < 2; ++i) EXPECT_NEAR(vx[i], gradient[i], 1e-11 * (1 + std::abs(vx[i])));
  }
}

// The structured Jacobian (the envelope theorem) is the autodiff one, with the control limit
// active and not.
TEST(SplineModel, StructuredJacobianIsAutodiff) {
  Pendulum problem;
  problem.control_limits.type = ControlLimitType::kClip;
  problem.control_limits.lower << -8.0;
  problem.control_limits.upper << 8.0;
  ValueModelOptions options;
  options.basis = Basis::kSpline;
  ValueModel model(options, SplineGrid(problem.domain.lower, problem.domain.upper,
                                       Eigen::Vector2i(6, 6)));
  model.set_quadratic(SolveLqr(problem).p);
  std::mt19937_64 engine(4);
  std::normal_distribution<double> normal;
  for (int k = 0; k < model.num_hidden(); ++k) (*model.mutable_beta())[k] = 3 * normal(engine);
  const ControlLaw<1> law = MakeControlLaw(problem);
  const internal::SplineBlocks layout =
      internal::MakeSplineBlocks(model.grid(), internal::kSplineRun);
  ProjectOntoOriginNullSpace(layout, model.mutable_beta());
  std::vector<double> places = internal::ToPlaces(layout, model.beta());
  int saturated = 0;
  for (const Eigen::Vector2d x :
       {Eigen::Vector2d(0.05, -0.1), Eigen::Vector2d(1.4, 1.9), Eigen::Vector2d(-1.2, 0.4)}) {
    internal::SplinePoint<2, 1> point;
    problem.Drift(x.data(), point.drift);
    problem.InputMatrix(x.data(), point.input);
    point.state_cost = problem.StateCost(x.data());
    point.weight = 0.7;
    model.QuadraticGradient(x.data(), point.quadratic_gradient);
    std::vector<int> indices;
    model.grid().ForEachLocal(x.data(), x.data(), [&](int index, double, const double* g) {
      indices.push_back(index);
      point.gradients.insert(point.gradients.end(), g, g + 2);
    });
    point.row.Locate(layout, indices);
    const std::vector<int32_t> sizes = point.row.Sizes(layout);
    const std::vector<double*> blocks = point.row.Pointers(layout, places.data());
    const int count = static_cast<int>(sizes.size());
    EXPECT_LT(count, 16);  // runs of coefficients, not one block each
    internal::SplineHjbCostFunction<2, 1> structured(&point, &law, &layout);
    ceres::DynamicAutoDiffCostFunction<internal::SplineHjbFunctor<2, 1>, kAutoDiffStride> autodiff(
        new internal::SplineHjbFunctor<2, 1>(&point, &law));
    for (int size : sizes) autodiff.AddParameterBlock(size);
    autodiff.SetNumResiduals(1);
    std::vector<std::vector<double>> ja(count), jb(count);
    std::vector<double*> pa(count), pb(count);
    for (int k = 0; k < count; ++k) {
      // Filled with NaN: every entry, the zeros too, must be written.
      ja[k].assign(sizes[k], std::nan(""));
      jb[k].assign(sizes[k], std::nan(""));
      pa[k] = ja[k].data();
      pb[k] = jb[k].data();
    }
    double ra, rb;
    ASSERT_TRUE(structured.Evaluate(blocks.data(), &ra, pa.data()));
    ASSERT_TRUE(autodiff.Evaluate(blocks.data(), &rb, pb.data()));
    EXPECT_NEAR(ra, rb, 1e-12 * (1 + std::abs(ra)));
    for (int k = 0; k < count; ++k) {
      for (int j = 0; j < sizes[k]; ++j) {
        EXPECT_NEAR(ja[k][j], jb[k][j], 1e-10 * (1 + std::abs(ja[k][j])));
      }
    }
    // Whether this point's control is on its bound.
    double vx[2], u[1];
    model.Gradient(x.data(), vx);
    double p = point.input[0] * vx[0] + point.input[1] * vx[1];
    law.Minimize(&p, u);
    saturated += std::abs(u[0]) == 8.0;
  }
  EXPECT_GE(saturated, 1);
  EXPECT_LT(saturated, 3);
}

// With no limit the double integrator's V* is the LQR value, which beta = 0 holds: the solve
// stops at once, exact on held-out points.
TEST(SplineSolve, ExactAtTheLqrValue) {
  const DoubleIntegrator problem;
  SolverOptions options;
  options.model.basis = Basis::kSpline;
  options.model.spline_spacing = 0.2;
  options.region.type = TrainingRegion::kDomain;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  EXPECT_TRUE(model.is_spline());
  const PointMatrix points =
      ValidationPoints(problem.domain.lower, problem.domain.upper, 9);
  double worst = 0;
  for (int i = 0; i < points.rows(); ++i) {
    double v;
    ASSERT_TRUE(problem.ExactValue(points.row(i).data(), &v));
    worst = std::max(worst, std::abs(model.Value(points.row(i).data()) - v));
  }
  EXPECT_LE(worst, 1e-12);
}

// Under a limit V* has no closed form: the spline's V and closed loop against the trajectory
// optimiser, from starts over the whole domain, corners included.
TEST(SplineSolve, LimitedProblemMatchesTheVerifier) {
  Nonlinear problem;
  problem.control_limits.type = ControlLimitType::kClip;
  problem.control_limits.lower << -0.5;
  problem.control_limits.upper << 0.5;
  SolverOptions options;
  options.model.basis = Basis::kSpline;
  options.model.spline_spacing = 0.05;
  options.ceres.num_threads = 2;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  EXPECT_TRUE(summary.refined);
  const PointMatrix starts = SpreadPoints(problem.domain.lower, problem.domain.upper, 12, 5);
  const VerificationReport report = Verify(problem, model, starts, VerificationOptions());
  const VerificationSummary& s = report.summary;
  ASSERT_EQ(s.verified, 12);
  EXPECT_LE(s.median_value_error, 1e-5);
  EXPECT_LE(s.max_value_error, 1e-4);
  EXPECT_LE(s.max_learned_gap, 1e-4);
  EXPECT_EQ(s.learned_worse_than_lqr, 0);
}

// A spline start off the origin constraint's null space (a model from elsewhere, on the same
// grid) is projected onto it, which keeps its V: with no refinement the solve returns it.
TEST(SplineSolve, StartOffTheNullSpaceKeepsItsValue) {
  const Pendulum problem;
  SolverOptions options;
  options.model.basis = Basis::kSpline;
  options.ceres.max_num_iterations = 0;
  options.model.spline_spacing = 0.25;
  const SplineGrid grid(problem.domain.lower, problem.domain.upper,
                        SplineGrid::CellsFor(problem.domain.lower, problem.domain.upper,
                                             internal::InputScale(problem.domain.lower,
                                                                  problem.domain.upper),
                                             options.model.spline_spacing));
  ValueModel start(options.model, grid);
  start.set_quadratic(SolveLqr(problem).p);
  std::mt19937_64 engine(9);
  std::normal_distribution<double> normal;
  for (int k = 0; k < start.num_hidden(); ++k) (*start.mutable_beta())[k] = 0.1 * normal(engine);
  const internal::SplineBlocks layout = internal::MakeSplineBlocks(grid, internal::kSplineRun);
  ASSERT_FALSE(internal::OnOriginNullSpace(layout, start.beta()));
  const PointMatrix points = SamplePoints(Sampling::kHalton, problem.domain.lower,
                                          problem.domain.upper, 200, 1);
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(SolveOnPoints(problem, options, points, problem.domain.lower, problem.domain.upper,
                            &model, &summary, &start))
      << summary.message;
  ASSERT_TRUE(model.grid() == grid);
  EXPECT_TRUE(internal::OnOriginNullSpace(layout, model.beta()));
  const PointMatrix held_out = ValidationPoints(problem.domain.lower, problem.domain.upper, 11);
  for (int i = 0; i < held_out.rows(); ++i) {
    const double* x = held_out.row(i).data();
    EXPECT_NEAR(model.Value(x), start.Value(x), 1e-9 * (1 + std::abs(start.Value(x))));
  }
}

// On a grown grid the solve starts from the last V's fit, unless the LQR value costs less than
// kLqrStartShare of it: a trained start is kept, a wild one is not.
TEST(SplineSolve, GrownGridStartsFromTheFitOrTheLqrValue) {
  Pendulum problem;
  problem.control_limits.type = ControlLimitType::kClip;
  problem.control_limits.lower << -8.0;
  problem.control_limits.upper << 8.0;
  SolverOptions options;
  options.model.basis = Basis::kSpline;
  options.model.spline_spacing = 0.25;
  options.region.type = TrainingRegion::kDomain;
  ValueModel trained;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &trained, &summary)) << summary.message;
  // A larger box: the grid grows, and the last grid's V is extrapolated beyond it.
  const Eigen::Vector2d lower = 1.3 * problem.domain.lower, upper = 1.3 * problem.domain.upper;
  const PointMatrix points = SamplePoints(Sampling::kHalton, lower, upper, 300, 2);
  options.ceres.max_num_iterations = 0;
  auto start_cost = [&](const ValueModel* initial) {
    ValueModel model;
    SolverSummary s;
    EXPECT_TRUE(SolveOnPoints(problem, options, points, lower, upper, &model, &s, initial))
        << s.message;
    EXPECT_FALSE(model.grid() == trained.grid());
    return s.initial_cost;
  };
  const double lqr = start_cost(nullptr);
  const double fitted = start_cost(&trained);
  EXPECT_NE(fitted, lqr);
  EXPECT_LT(fitted, lqr / internal::kLqrStartShare);
  ValueModel wild = trained;
  *wild.mutable_beta() *= 1e3;
  EXPECT_EQ(start_cost(&wild), lqr);
}

// Three states, where V is not the LQR value (Q R not a multiple of I): the solve on its blocks,
// the origin's on the null space and the elimination by nested dissection, against the
// optimiser at starts whose optimal trajectories stay in the domain.
TEST(SplineSolve, ThreeStatesMatchTheVerifier) {
  Detumbling problem;
  problem.state_weight << 1.0, 2.0, 3.0;
  SolverOptions options;
  options.model.basis = Basis::kSpline;
  options.model.spline_spacing = 0.125;
  options.region.type = TrainingRegion::kDomain;
  options.ceres.num_threads = 2;
  ValueModel model;
  SolverSummary summary;
  ASSERT_TRUE(Solve(problem, options, &model, &summary)) << summary.message;
  EXPECT_TRUE(summary.refined);
  EXPECT_EQ(model.num_hidden(), 19 * 19 * 19);
  const PointMatrix starts =
      SpreadPoints(-0.5 * Eigen::Vector3d::Ones(), 0.5 * Eigen::Vector3d::Ones(), 8, 3);
  VerificationOptions verification;
  verification.num_threads = 2;
  const VerificationReport report = Verify(problem, model, starts, verification);
  const VerificationSummary& s = report.summary;
  ASSERT_EQ(s.verified, 8);
  EXPECT_LE(s.median_value_error, 1e-4);
  EXPECT_LE(s.max_value_error, 1e-3);
  EXPECT_LE(s.max_learned_gap, 1e-4);
}

// The basis fit refits a spline model's own coefficients to J_opt, and draws its fresh bases as
// neurons.
TEST(SplineModel, BasisFitRefitsTheSplineAndDrawsNeurons) {
  const ValueModel truth = [] {
    ValueModel m = RandomSplineModel(7);
    *m.mutable_beta() *= 0.01;
    return m;
  }();
  ValueModel trained = truth;
  trained.mutable_beta()->setZero();
  VerificationReport report;
  const PointMatrix starts = SpreadPoints(Eigen::Vector2d(-1, -2), Eigen::Vector2d(1.5, 2), 120, 4);
  for (int r = 0; r < starts.rows(); ++r) {
    StartVerification v;
    v.x0 = starts.row(r).transpose();
    v.optimizer_success = v.optimizer_converged = true;
    v.j_opt = truth.Value(v.x0.data());
    ASSERT_GT(v.j_opt, 0);
    v.value = trained.Value(v.x0.data());
    v.value_error = std::abs(v.value - v.j_opt) / v.j_opt;
    report.starts.push_back(v);
  }
  report.summary = internal::Summarize(report.starts);
  BasisFitOptions options;
  options.sizes = {20};
  options.lower = Eigen::Vector2d(-1, -2);
  options.upper = Eigen::Vector2d(1.5, 2);
  const BasisFitReport fit = FitBasisToOptimum(trained, report, options);
  ASSERT_TRUE(fit.success) << fit.message;
  EXPECT_EQ(fit.refit.num_hidden, trained.num_hidden());
  EXPECT_GE(fit.model_median, 1e-4);
  ASSERT_EQ(fit.sizes.size(), 1u);
  EXPECT_EQ(fit.sizes[0].num_hidden, 20);
  EXPECT_TRUE(fit.sizes[0].success) << fit.sizes[0].message;
}

// Bad spline settings are refused before any work.
TEST(SplineSolve, RejectsBadOptions) {
  std::string error;
  SolverOptions options;
  options.model.basis = Basis::kSpline;
  options.model.origin_constraint = OriginConstraint::kValue;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("value_gradient_hessian"), std::string::npos) << error;
  options = SolverOptions();
  options.model.basis = Basis::kSpline;
  options.spline_points_per_cell = 0;
  EXPECT_FALSE(options.IsValid(&error));
  options = SolverOptions();
  options.model.basis = Basis::kSpline;
  options.model.spline_spacing = 1e-6;
  options.region.type = TrainingRegion::kDomain;
  ValueModel model;
  SolverSummary summary;
  EXPECT_FALSE(Solve(DoubleIntegrator(), options, &model, &summary));
  EXPECT_NE(summary.message.find("spline_spacing"), std::string::npos) << summary.message;
  // More points than the machine holds, refused before any is drawn.
  options.model.spline_spacing = 0;
  options.spline_points_per_cell = 1000000;
  EXPECT_FALSE(Solve(DoubleIntegrator(), options, &model, &summary));
  EXPECT_NE(summary.message.find("spline_points_per_cell"), std::string::npos) << summary.message;
  options.spline_points_per_cell = 4;
  EXPECT_FALSE(Solve(Chain<5>(), options, &model, &summary));
  EXPECT_NE(summary.message.find("at most 4 states"), std::string::npos) << summary.message;
}

// A saved spline model loads to the same V bit for bit; a grid that does not match its
// coefficients is refused; the C export says it has no spline path.
TEST(SplineModel, SavedAndLoaded) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("xtfc_spline_" + std::to_string(getpid()));
  fs::create_directories(dir);
  SavedModel saved;
  saved.problem = "double_integrator";
  saved.domain_lower = Eigen::Vector2d(-1.0, -2.0);
  saved.domain_upper = Eigen::Vector2d(1.5, 2.0);
  saved.num_controls = 1;
  saved.model = RandomSplineModel();
  std::string error;
  const std::string path = (dir / "m.json").string();
  ASSERT_TRUE(SaveModel(path, saved, &error)) << error;
  SavedModel loaded;
  ASSERT_TRUE(LoadModel(path, &loaded, &error)) << error;
  ASSERT_TRUE(loaded.model.is_spline());
  EXPECT_TRUE(loaded.model.grid() == saved.model.grid());
  for (const Eigen::Vector2d x : {Eigen::Vector2d(0.3, -0.8), Eigen::Vector2d(1.7, 2.2)}) {
    EXPECT_EQ(loaded.model.Value(x.data()), saved.model.Value(x.data()));
  }
  // Edited files: each refused with a reason, none crashes or allocates what it asks for.
  const nlohmann::json good = nlohmann::json::parse(ModelText(saved));
  const struct {
    std::function<void(nlohmann::json*)> edit;
    const char* expect;
  } mutants[] = {
      {[](nlohmann::json* j) { (*j)["spline_grid"]["cells"][0] = 6; }, "num_hidden"},
      {[](nlohmann::json* j) { (*j)["spline_grid"]["cells"][0] = -5; }, "positive integers"},
      {[](nlohmann::json* j) { (*j)["spline_grid"]["cells"][0] = 2.5; }, "positive integers"},
      {[](nlohmann::json* j) { (*j)["spline_grid"]["cells"] = {100000, 100000}; },
       "more than 2000000 coefficients"},
      {[](nlohmann::json* j) { (*j)["spline_grid"]["lower"][1] = 3.0; }, "is not below"},
      {[](nlohmann::json* j) { (*j)["spline_grid"]["upper"] = {1.0}; }, "spline_grid.upper"},
      {[](nlohmann::json* j) { j->erase("spline_grid"); }, "'spline_grid' must have"},
      {[](nlohmann::json* j) { (*j)["basis"] = "wavelets"; }, "'basis' must be"},
      {[](nlohmann::json* j) { (*j)["origin_constraint"] = "value"; },
       "spline needs origin_constraint value_gradient_hessian"},
      {[](nlohmann::json* j) { (*j)["beta"].erase(0); }, "'beta'"},
  };
  int i = 0;
  for (const auto& m : mutants) {
    nlohmann::json j = good;
    m.edit(&j);
    const std::string path_i = (dir / ("bad" + std::to_string(i++) + ".json")).string();
    std::ofstream(path_i) << j.dump(1);
    EXPECT_FALSE(LoadModel(path_i, &loaded, &error)) << m.expect;
    EXPECT_NE(error.find(m.expect), std::string::npos) << error;
  }
  fs::remove_all(dir);

  CExport code;
  EXPECT_FALSE(ExportC(DoubleIntegrator(), saved.model, saved.domain_lower, saved.domain_upper,
                       CExportOptions(), &code, &error));
  EXPECT_NE(error.find("spline"), std::string::npos) << error;
}

}  // namespace
}  // namespace xtfc
