// The optimal cost from one start by trajectory optimisation: an optimum that owes nothing to
// the value function, to check a learned V (and its closed loop) where no closed form exists.
//
// The infinite-horizon problem min int_0^inf r(x) + g(u) dt, x' = A(x) + B(x) u, x(0) = x0 is
// truncated at a horizon T with the LQR value of the linearisation as terminal cost,
//
//   J_T,h = sum_k sum_s h_k b_s [r(X_ks) + g(U_ks)] + x_K^T P x_K,
//
// and transcribed by direct multiple shooting: the states x_k and controls u_k at the mesh nodes
// t_0 = 0 < ... < t_K = T are the unknowns, u(t) is piecewise linear between nodes, and each
// interval is one classical RK4 step whose stage states X_ks carry the quadrature of the running
// cost (weights b = 1/6, 1/3, 1/3, 1/6: exactly RK4 on the cost as an extra state). Under the
// tanh limit the unknowns are v_k with u_k = ubar tanh(v_k), whose cost is smooth and finite for
// every v: no constraint. Shooting state by state keeps open-loop-unstable plants well
// conditioned (the pendulum's sin x1 doubles its error every 0.18 s).
//
// Ceres solves least squares, not equality-constrained problems, so the continuity defects
// d_k = x_{k+1} - RK4(x_k, u_k, u_{k+1}) are enforced by the method of multipliers (augmented
// Lagrangian): each outer iteration minimises the cost plus sum_k lambda_k . d_k + rho/2 |d_k|^2
// with Ceres' Levenberg-Marquardt (dogleg where LM stalls) on a sparse (block-banded)
// normal-equations system (SuiteSparse), then sets lambda_k += rho d_k, until every |d_k| is
// below defect_tolerance |x0|. A clipped box is enforced the same way, by Powell-Hestenes-
// Rockafellar multipliers on u_k's bounds (BoundPenalty): Ceres' own parameter bounds project
// its steps and stall once many controls sit on a bound. The running cost enters as residuals whose squares
// sum to it: the problem's StateCostResiduals where it has them (then Gauss-Newton is exact for
// quadratic costs), else sqrt(r(x)); R's Cholesky factor for u^T R u; a smooth square root of
// the tanh limit's cost.
//
// The solve reports its own convergence: the mesh is refined (every interval halved) until J
// changes by less than tolerance relative, then the horizon is doubled until it does too.
// error_estimate is the sum of the last two changes; for smooth solutions RK4's error after
// halving is ~1/16 of the change, so it is conservative. The start guess is the clipped LQR
// closed loop, which also chooses T (the time at which its x^T P x falls to terminal_ratio of
// the start's). The optimum found is local: a guess trajectory (e.g. a learned closed loop) can
// be given to look for a better one.
//
//   xtfc::TrajectoryOptimizerOptions options;
//   xtfc::TrajectoryOptimum opt = xtfc::OptimizeTrajectory(problem, x0, options);
//   if (opt.success) std::cout << opt.cost << " +- " << opt.error_estimate;

#ifndef XTFC_TRAJECTORY_OPTIMIZATION_H_
#define XTFC_TRAJECTORY_OPTIMIZATION_H_

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iomanip>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "Eigen/Cholesky"
#include "Eigen/Core"
#include "ceres/autodiff_cost_function.h"
#include "ceres/problem.h"
#include "ceres/solver.h"
#include "glog/logging.h"
#include "xtfc/control.h"
#include "xtfc/lqr.h"
#include "xtfc/problem.h"

namespace xtfc {

struct TrajectoryOptimizerOptions {
  // Horizon T [s]. 0 (default) chooses it: the time at which x^T P x along the clipped LQR
  // closed loop falls to terminal_ratio of its value at x0. The terminal cost x^T P x is then
  // off by O(|x(T)|^3) for a non-quadratic V, ~1e-9 of J at the default ratio.
  double horizon = 0;
  double terminal_ratio = 1e-6;
  // Largest horizon tried, also by the doublings [s].
  double max_horizon = 2000;
  // Intervals of the first mesh, and the ratio of its last step to its first: steps grow
  // geometrically because states decay towards the origin, where the dynamics are slow.
  int num_intervals = 100;
  double step_growth = 10;
  // Refinement (every interval halved) and horizon doubling stop once J changes by at most
  // tolerance relative; at most max_refinements and max_horizon_doublings of each. For smooth
  // optimal controls RK4's error after the last halving is ~1/16 of the change; where a box
  // limit switches on and off, u(t) has kinks and the error falls only ~4x per halving, ~1/3 of
  // the change.
  double tolerance = 1e-6;
  int max_refinements = 5;
  int max_horizon_doublings = 3;
  // Continuity defects |d_k|_inf at convergence, relative to max(1, |x0|_inf).
  double defect_tolerance = 1e-10;
  // Outer (multiplier) iterations per mesh, and Ceres iterations per inner solve.
  int max_outer_iterations = 30;
  int max_num_iterations = 500;

  bool IsValid(std::string* error) const;
};

struct TrajectoryOptimum {
  bool success = false;
  std::string message;  // why not, when not
  double cost = std::numeric_limits<double>::quiet_NaN();  // J_opt on the last mesh
  // Changes of J at the last refinement and the last horizon doubling, and their sum.
  double step_change = std::numeric_limits<double>::quiet_NaN();
  double horizon_change = std::numeric_limits<double>::quiet_NaN();
  double error_estimate = std::numeric_limits<double>::quiet_NaN();
  // True when both changes are within tolerance (relative to cost).
  bool converged = false;
  double horizon = 0;
  int num_intervals = 0;
  int refinements = 0;
  int horizon_doublings = 0;
  double max_defect = 0;  // |d_k|_inf on the last mesh
  double terminal_cost = 0;
  int ceres_iterations = 0;  // over every solve
  double seconds = 0;
  // J on the first mesh, before any refinement or doubling. The first mesh depends on x0 and the
  // options alone, so two solves from one start that agree here found the same local optimum.
  double first_mesh_cost = std::numeric_limits<double>::quiet_NaN();
  // The first mesh's optimum was the known one (OptimizeTrajectory's known_first_mesh_cost):
  // the solve stopped there, and cost is that mesh's (success, not converged).
  bool same_as_known = false;
  // The optimal trajectory on the last mesh: K + 1 nodes, row-major.
  std::vector<double> t;
  std::vector<double> x;  // (K + 1) x n
  std::vector<double> u;  // (K + 1) x m
};

// A trajectory to start from: node times, states and controls (row-major), e.g. a simulated
// closed loop. It is interpolated onto the mesh; beyond its last time the clipped LQR guess
// continues from its last state.
struct TrajectoryGuess {
  std::vector<double> t;
  std::vector<double> x;
  std::vector<double> u;
};

namespace internal {

template <typename P, typename = void>
struct HasStateCostResiduals : std::false_type {};
template <typename P>
struct HasStateCostResiduals<
    P, std::void_t<decltype(P::kNumStateCostResiduals),
                   decltype(std::declval<const P&>().StateCostResiduals(
                       std::declval<const double*>(), std::declval<double*>()))>>
    : std::true_type {};

template <typename Problem>
constexpr int NumStateCostResiduals() {
  if constexpr (HasStateCostResiduals<Problem>::value) {
    return Problem::kNumStateCostResiduals;
  } else {
    return 1;
  }
}

// e with |e|^2 = r(x).
template <typename Problem, typename T>
void StateCostResiduals(const Problem& problem, const T* x, T* e) {
  if constexpr (HasStateCostResiduals<Problem>::value) {
    problem.StateCostResiduals(x, e);
  } else {
    using std::sqrt;
    const T r = problem.StateCost(x);
    // sqrt has no derivative at 0; there the residual and its Jacobian are 0.
    e[0] = r > T(0.0) ? sqrt(r) : T(0.0);
  }
}

// sqrt(2 (q tanh q - log cosh q)) with the sign of q, smooth in q: the square root of the tanh
// limit's cost g(u) at u = ubar tanh(q), per unit R_kk ubar_k^2 (control.h):
// 2 ubar^2 int_0^y atanh = 2 ubar^2 (q tanh q - log cosh q) for y = tanh q. It grows like
// sqrt(2 |q|), so the cost stays finite however far q goes: the bound is never reached.
template <typename T>
T TanhCostRoot(const T& q) {
  using std::abs;
  using std::exp;
  using std::log1p;
  using std::sqrt;
  using std::tanh;
  // Below |q| = 1e-2 the series q sqrt(1 - q^2/2 + 2q^4/9 - 17q^6/180 + 62q^8/1575) leaves
  // < 1e-20 relative, and the closed form would lose its derivative at 0.
  if (abs(q) < T(1e-2)) {
    const T q2 = q * q;
    const T series =
        1.0 + q2 * (-0.5 + q2 * (2.0 / 9 + q2 * (-17.0 / 180 + q2 * (62.0 / 1575))));
    return q * sqrt(series);
  }
  const T a = abs(q);
  // log cosh q = |q| + log1p(exp(-2|q|)) - log 2, finite for every q.
  const T log_cosh = a + log1p(exp(-2.0 * a)) - std::log(2.0);
  const T root = sqrt(2.0 * (q * tanh(q) - log_cosh));
  return q > T(0.0) ? root : -root;
}

// The control as a function of the variable v that Ceres sees:
//   kNone, kClip  u = v (the box is enforced by multipliers, BoundPenalty)
//   kTanh         u = ubar tanh v, the form of the tanh limit's own minimiser, whose cost is
//                 smooth in v (TanhCostRoot) and whose bound is never reached: no constraint.
template <int m>
class ControlMap {
 public:
  explicit ControlMap(const ControlLimits<m>& limits) : limits_(limits) {}
  const ControlLimits<m>& limits() const { return limits_; }

  template <typename T>
  void ToControl(const T* v, T* u) const {
    using std::sin;
    using std::tanh;
    for (int k = 0; k < m; ++k) {
      switch (limits_.type) {
        case ControlLimitType::kNone:
        case ControlLimitType::kClip:
          u[k] = v[k];
          break;
        case ControlLimitType::kTanh:
          u[k] = limits_.upper[k] * tanh(v[k]);
          break;
      }
    }
  }

  // A v for u (inside the tanh limit's open box).
  void ToVariable(const double* u, double* v) const {
    for (int k = 0; k < m; ++k) {
      switch (limits_.type) {
        case ControlLimitType::kNone:
        case ControlLimitType::kClip:
          v[k] = u[k];
          break;
        case ControlLimitType::kTanh:
          v[k] = std::atanh(std::clamp(u[k] / limits_.upper[k], -1 + 1e-12, 1 - 1e-12));
          break;
      }
    }
  }

 private:
  ControlLimits<m> limits_;
};

// The control cost as residuals of the control variable v (ControlMap): |e|^2 = g(u(v)).
template <int m>
class ControlCostRoot {
 public:
  explicit ControlCostRoot(const ControlLaw<m>& law) : map_(law.limits()) {
    const Eigen::Matrix<double, m, m>& r = law.control_weight();
    // u^T R u = |U u|^2 with R = U^T U.
    upper_ = r.llt().matrixU();
    for (int k = 0; k < m; ++k) tanh_scale_[k] = std::sqrt(r(k, k)) * law.limits().upper[k];
  }
  const ControlMap<m>& map() const { return map_; }

  template <typename T>
  void operator()(const T* v, T* e) const {
    if (map_.limits().type == ControlLimitType::kTanh) {
      for (int k = 0; k < m; ++k) e[k] = tanh_scale_[k] * TanhCostRoot(v[k]);
      return;
    }
    T u[m];
    map_.ToControl(v, u);
    for (int k = 0; k < m; ++k) {
      e[k] = T(0.0);
      for (int l = k; l < m; ++l) e[k] += upper_(k, l) * u[l];
    }
  }

 private:
  ControlMap<m> map_;
  Eigen::Matrix<double, m, m> upper_;
  double tanh_scale_[m] = {};
};

// The multipliers and penalties the defect and bound residuals read; updated between inner
// solves.
struct MultiplierState {
  std::vector<double> lambda;  // K x n: continuity defects
  double sqrt_penalty = 1;
  std::vector<double> mu;                  // (K + 1) x 2m: u <= hi (first m), u >= lo
  std::vector<double> sqrt_bound_penalty;  // K + 1
};

// The box lo <= u_k <= hi by the Powell-Hestenes-Rockafellar augmented Lagrangian: residuals
// sqrt(rho) max(0, u - hi + mu / rho) and sqrt(rho) max(0, lo - u + mu / rho), whose squares are
// continuously differentiable and, with mu += rho (violation) clamped at 0, exact at convergence.
// Ceres' own parameter bounds project its steps and stall once many controls sit on a bound.
template <int m>
class BoundPenalty {
 public:
  BoundPenalty(const ControlLimits<m>& limits, const MultiplierState* multipliers, int node)
      : limits_(limits), multipliers_(multipliers), node_(node) {}
  template <typename T>
  bool operator()(const T* u, T* residuals) const {
    const double w = multipliers_->sqrt_bound_penalty[node_];
    const double* mu = multipliers_->mu.data() + node_ * 2 * m;
    for (int k = 0; k < m; ++k) {
      const T over = u[k] - limits_.upper[k] + mu[k] / (w * w);
      const T under = limits_.lower[k] - u[k] + mu[m + k] / (w * w);
      residuals[k] = over > T(0.0) ? w * over : T(0.0);
      residuals[m + k] = under > T(0.0) ? w * under : T(0.0);
    }
    return true;
  }

 private:
  ControlLimits<m> limits_;
  const MultiplierState* multipliers_;
  int node_;
};

// x' = A(x) + B(x) u.
template <typename Problem, typename T>
void Dynamics(const Problem& problem, const T* x, const T* u, T* xdot) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  T b[n * m];
  problem.Drift(x, xdot);
  problem.InputMatrix(x, b);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < m; ++k) xdot[i] += b[i * m + k] * u[k];
  }
}

// One interval: RK4 with the control variable v linear from v0 to v1 (u = map(v)); the stage
// states and control variables go to xs, vs (4 x n, 4 x m) for the cost quadrature.
template <typename Problem, typename T>
void Rk4Interval(const Problem& problem, const ControlMap<Problem::kNumControls>& map, double h,
                 const T* x, const T* v0, const T* v1, T* x_next, T* xs, T* vs) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  T k[4][n];
  for (int c = 0; c < m; ++c) {
    vs[c] = v0[c];
    vs[m + c] = vs[2 * m + c] = 0.5 * (v0[c] + v1[c]);
    vs[3 * m + c] = v1[c];
  }
  static constexpr double kAdvance[4] = {0.0, 0.5, 0.5, 1.0};
  for (int s = 0; s < 4; ++s) {
    T* stage = xs + s * n;
    for (int i = 0; i < n; ++i) stage[i] = s == 0 ? x[i] : x[i] + (kAdvance[s] * h) * k[s - 1][i];
    T u[m];
    map.ToControl(vs + s * m, u);
    Dynamics(problem, stage, u, k[s]);
  }
  for (int i = 0; i < n; ++i) {
    x_next[i] = x[i] + (h / 6.0) * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
  }
}

constexpr double kRk4Weights[4] = {1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0};

// One shooting interval's residuals: the cost quadrature (4 stages of state and control cost
// roots, weighted by sqrt(h b_s)), then the defect sqrt(rho) d + lambda / sqrt(rho).
template <typename Problem>
class ShootingInterval {
 public:
  static constexpr int n = Problem::kNumStates;
  static constexpr int m = Problem::kNumControls;
  static constexpr int kStateRoots = NumStateCostResiduals<Problem>();
  static constexpr int kCostResiduals = 4 * (kStateRoots + m);
  static constexpr int kNumResiduals = kCostResiduals + n;

  ShootingInterval(const Problem* problem, const ControlCostRoot<m>* control, double h,
                   const MultiplierState* multipliers, int index)
      : problem_(problem), control_(control), h_(h), multipliers_(multipliers), index_(index) {}

  template <typename T>
  bool operator()(const T* x, const T* u0, const T* u1, const T* x_next, T* residuals) const {
    T end[n];
    T xs[4 * n];
    T us[4 * m];
    Rk4Interval(*problem_, control_->map(), h_, x, u0, u1, end, xs, us);
    for (int s = 0; s < 4; ++s) {
      const double weight = std::sqrt(h_ * kRk4Weights[s]);
      T* e = residuals + s * (kStateRoots + m);
      StateCostResiduals(*problem_, xs + s * n, e);
      (*control_)(us + s * m, e + kStateRoots);
      for (int j = 0; j < kStateRoots + m; ++j) e[j] *= weight;
    }
    const double w = multipliers_->sqrt_penalty;
    const double* lambda = multipliers_->lambda.data() + index_ * n;
    for (int i = 0; i < n; ++i) {
      residuals[kCostResiduals + i] = w * (x_next[i] - end[i]) + lambda[i] / w;
    }
    using std::isfinite;
    for (int j = 0; j < kNumResiduals; ++j) {
      if (!isfinite(residuals[j])) return false;
    }
    return true;
  }

 private:
  const Problem* problem_;
  const ControlCostRoot<m>* control_;
  double h_;
  const MultiplierState* multipliers_;
  int index_;
};

// x^T P x = |U x|^2, P = U^T U.
template <int n>
class TerminalCost {
 public:
  explicit TerminalCost(const Eigen::Matrix<double, n, n>& upper) : upper_(upper) {}
  template <typename T>
  bool operator()(const T* x, T* residuals) const {
    for (int i = 0; i < n; ++i) {
      residuals[i] = T(0.0);
      for (int j = i; j < n; ++j) residuals[i] += upper_(i, j) * x[j];
    }
    return true;
  }

 private:
  Eigen::Matrix<double, n, n> upper_;
};

// Mesh helpers (trajectory_optimization.cc).
// K + 1 node times from 0 to horizon, steps growing geometrically by `growth` from first to last.
std::vector<double> GeometricMesh(double horizon, int intervals, double growth);
// Every interval halved.
std::vector<double> RefineMesh(const std::vector<double>& t);
// Continues the mesh with its last step until it reaches horizon.
std::vector<double> ExtendMesh(const std::vector<double>& t, double horizon);
// Rows of values (cols each, at times t) linearly interpolated at the times `at` (clamped).
std::vector<double> Interpolate(const std::vector<double>& t, const std::vector<double>& values,
                                int cols, const std::vector<double>& at);
// A solver able to factor the shooting problem's banded normal equations.
ceres::LinearSolverType ShootingLinearSolver();

}  // namespace internal

// One transcription on a fixed mesh: the augmented-Lagrangian loop around Ceres. Exposed for
// tests and tools; OptimizeTrajectory is the usual entry point.
template <typename Problem>
class ShootingProblem {
 public:
  static constexpr int n = Problem::kNumStates;
  static constexpr int m = Problem::kNumControls;

  // x and u hold the guess at the nodes of t (row-major) and get the solution.
  // terminal_root is U with x^T P x = |U x|^2. lambda (K x n) and mu_density ((K + 1) x 2m,
  // the box multipliers per unit of their node's share of the time axis, which does not change
  // when the mesh is refined) start the multipliers; missing values are 0.
  ShootingProblem(const Problem& problem, const Eigen::MatrixXd& terminal_root,
                  std::vector<double> t, std::vector<double> x, std::vector<double> u,
                  std::vector<double> lambda, std::vector<double> mu_density)
      : problem_(problem),
        law_(MakeControlLaw(problem)),
        control_(law_),
        t_(std::move(t)),
        x_(std::move(x)),
        v_(u.size()) {
    terminal_upper_ = terminal_root;
    for (size_t k = 0; k < t_.size(); ++k) control_.map().ToVariable(&u[k * m], &v_[k * m]);
    multipliers_.lambda = std::move(lambda);
    multipliers_.lambda.resize(num_intervals() * n, 0.0);
    mu_density.resize((num_intervals() + 1) * 2 * m, 0.0);
    multipliers_.mu.resize(mu_density.size());
    for (int k = 0; k <= num_intervals(); ++k) {
      for (int c = 0; c < 2 * m; ++c) {
        multipliers_.mu[k * 2 * m + c] = mu_density[k * 2 * m + c] * NodeShare(k);
      }
    }
  }

  int num_intervals() const { return static_cast<int>(t_.size()) - 1; }
  const std::vector<double>& t() const { return t_; }
  const std::vector<double>& x() const { return x_; }
  // The controls at the nodes, u = map(v) (ControlMap).
  std::vector<double> u() const {
    std::vector<double> u(v_.size());
    for (size_t k = 0; k < t_.size(); ++k) control_.map().ToControl(&v_[k * m], &u[k * m]);
    return u;
  }
  const std::vector<double>& lambda() const { return multipliers_.lambda; }
  std::vector<double> mu_density() const {
    std::vector<double> density(multipliers_.mu.size());
    for (int k = 0; k <= num_intervals(); ++k) {
      for (int c = 0; c < 2 * m; ++c) {
        density[k * 2 * m + c] = multipliers_.mu[k * 2 * m + c] / NodeShare(k);
      }
    }
    return density;
  }

  // Runs the multiplier loop; false with a reason if Ceres fails or the constraints (continuity,
  // and the box for kClip) are not met to defect_tolerance.
  bool Solve(const TrajectoryOptimizerOptions& options, double defect_scale, int* iterations,
             std::string* error) {
    ceres::Problem::Options problem_options;
    ceres::Problem ceres_problem(problem_options);
    const int intervals = num_intervals();
    for (int k = 0; k <= intervals; ++k) {
      ceres_problem.AddParameterBlock(&x_[k * n], n);
      ceres_problem.AddParameterBlock(&v_[k * m], m);
    }
    ceres_problem.SetParameterBlockConstant(&x_[0]);
    using Interval = internal::ShootingInterval<Problem>;
    for (int k = 0; k < intervals; ++k) {
      auto* cost = new ceres::AutoDiffCostFunction<Interval, Interval::kNumResiduals, n, m, m, n>(
          new Interval(&problem_, &control_, t_[k + 1] - t_[k], &multipliers_, k));
      ceres_problem.AddResidualBlock(cost, nullptr, &x_[k * n], &v_[k * m], &v_[(k + 1) * m],
                                     &x_[(k + 1) * n]);
    }
    using Terminal = internal::TerminalCost<n>;
    ceres_problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<Terminal, n, n>(new Terminal(terminal_upper_)), nullptr,
        &x_[intervals * n]);
    const ControlLimits<m> limits = GetControlLimits(problem_);
    const bool boxed = limits.type == ControlLimitType::kClip;
    if (boxed) {
      using Bound = internal::BoundPenalty<m>;
      for (int k = 0; k <= intervals; ++k) {
        ceres_problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<Bound, 2 * m, m>(new Bound(limits, &multipliers_, k)),
            nullptr, &v_[k * m]);
      }
    }

    ceres::Solver::Options solver;
    solver.linear_solver_type = internal::ShootingLinearSolver();
    // Levenberg-Marquardt is fastest where it converges; in the long shallow valleys of a
    // saturating control (the tanh limit deep in saturation) it zig-zags between accepted and
    // rejected steps for hundreds of iterations, where dogleg converges in tens. So LM gets
    // kLevenbergMarquardtIterations, and a solve that does not converge in them continues, for
    // the rest of this mesh, with dogleg.
    solver.trust_region_strategy_type =
        use_dogleg_ ? ceres::DOGLEG : ceres::LEVENBERG_MARQUARDT;
    solver.max_num_iterations = use_dogleg_ ? options.max_num_iterations
                                            : std::min(options.max_num_iterations,
                                                       kLevenbergMarquardtIterations);
    solver.function_tolerance = 1e-15;
    solver.gradient_tolerance = 1e-18;
    solver.parameter_tolerance = 1e-15;
    solver.logging_type = ceres::SILENT;
    if (VLOG_IS_ON(3)) {
      solver.logging_type = ceres::PER_MINIMIZER_ITERATION;
      solver.minimizer_progress_to_stdout = true;
    }
    double growth = 1;
    SetPenalties(growth);
    double control_scale = 1;
    for (int c = 0; c < m && boxed; ++c) {
      control_scale = std::max(control_scale, limits.upper[c] - limits.lower[c]);
    }
    double previous = std::numeric_limits<double>::infinity();
    for (int outer = 0; outer < options.max_outer_iterations; ++outer) {
      ceres::Solver::Summary summary;
      ceres::Solve(solver, &ceres_problem, &summary);
      *iterations += static_cast<int>(summary.iterations.size());
      if (!use_dogleg_ && summary.termination_type == ceres::NO_CONVERGENCE) {
        use_dogleg_ = true;
        solver.trust_region_strategy_type = ceres::DOGLEG;
        solver.max_num_iterations = options.max_num_iterations;
        ceres::Solve(solver, &ceres_problem, &summary);
        *iterations += static_cast<int>(summary.iterations.size());
      }
      if (!summary.IsSolutionUsable()) {
        *error = "trajectory optimisation: ceres: " + summary.message;
        return false;
      }
      const double defect = MaxDefect();
      const double violation = boxed ? MaxBoundViolation(limits) : 0.0;
      VLOG(2) << "trajectory optimisation: " << num_intervals() << " intervals, outer iteration "
              << outer << ": max defect " << defect << ", box violation " << violation
              << ", cost " << Cost() << "; " << summary.BriefReport();
      if (!std::isfinite(defect) || !std::isfinite(violation)) {
        *error = "trajectory optimisation: non-finite state";
        return false;
      }
      const double worst = std::max(defect / defect_scale, violation / control_scale);
      if (worst <= options.defect_tolerance) return true;
      // An inner solve that ran out of iterations is continued with the multipliers as they
      // are: updating them from an inexact minimiser made the defects grow (detumbling under a
      // torque box at 800 intervals). After one that converged, lambda += rho d and
      // mu = max(0, mu + rho (violation)); a stalled decrease then raises rho.
      if (summary.termination_type != ceres::CONVERGENCE) continue;
      UpdateMultipliers(limits, boxed);
      if (worst > 0.25 * previous) {
        growth *= 10;
        SetPenalties(growth);
      }
      previous = worst;
    }
    std::ostringstream why;
    why << std::setprecision(3)
        << "trajectory optimisation: the constraints did not close (max defect " << MaxDefect()
        << ")";
    *error = why.str();
    return false;
  }

  // The transcribed cost: the quadrature over every interval plus the terminal cost.
  double Cost(double* terminal = nullptr) const {
    double total = 0;
    for (int k = 0; k < num_intervals(); ++k) total += IntervalCost(k);
    double end = 0;
    const Eigen::Map<const Eigen::Matrix<double, n, 1>> xk(&x_[num_intervals() * n]);
    end = (terminal_upper_ * xk).squaredNorm();
    if (terminal != nullptr) *terminal = end;
    return total + end;
  }

  double MaxDefect() const {
    double worst = 0;
    for (int k = 0; k < num_intervals(); ++k) {
      double end[n];
      Defect(k, end);
      for (int i = 0; i < n; ++i) worst = std::max(worst, std::abs(end[i]));
    }
    return worst;
  }

 private:
  // d_k = x_{k+1} - RK4(x_k, u_k, u_{k+1}).
  void Defect(int k, double* d) const {
    double end[n], xs[4 * n], vs[4 * m];
    internal::Rk4Interval(problem_, control_.map(), t_[k + 1] - t_[k], &x_[k * n], &v_[k * m],
                          &v_[(k + 1) * m], end, xs, vs);
    for (int i = 0; i < n; ++i) d[i] = x_[(k + 1) * n + i] - end[i];
  }

  double IntervalCost(int k) const {
    const double h = t_[k + 1] - t_[k];
    double end[n], xs[4 * n], vs[4 * m];
    internal::Rk4Interval(problem_, control_.map(), h, &x_[k * n], &v_[k * m], &v_[(k + 1) * m],
                          end, xs, vs);
    double total = 0;
    for (int s = 0; s < 4; ++s) {
      double e[m];
      control_(vs + s * m, e);
      double g = 0;
      for (int c = 0; c < m; ++c) g += e[c] * e[c];
      total += h * internal::kRk4Weights[s] * (problem_.StateCost(xs + s * n) + g);
    }
    return total;
  }

  void UpdateMultipliers(const ControlLimits<m>& limits, bool boxed) {
    const double rho = multipliers_.sqrt_penalty * multipliers_.sqrt_penalty;
    for (int k = 0; k < num_intervals(); ++k) {
      double d[n];
      Defect(k, d);
      for (int i = 0; i < n; ++i) multipliers_.lambda[k * n + i] += rho * d[i];
    }
    if (!boxed) return;
    for (int k = 0; k <= num_intervals(); ++k) {
      const double w = multipliers_.sqrt_bound_penalty[k];
      double* mu = multipliers_.mu.data() + k * 2 * m;
      for (int c = 0; c < m; ++c) {
        const double u = v_[k * m + c];
        mu[c] = std::max(0.0, mu[c] + w * w * (u - limits.upper[c]));
        mu[m + c] = std::max(0.0, mu[m + c] + w * w * (limits.lower[c] - u));
      }
    }
  }

  double MaxBoundViolation(const ControlLimits<m>& limits) const {
    double worst = 0;
    for (int k = 0; k <= num_intervals(); ++k) {
      for (int c = 0; c < m; ++c) {
        const double u = v_[k * m + c];
        worst = std::max({worst, u - limits.upper[c], limits.lower[c] - u});
      }
    }
    return worst;
  }

  // The penalties relative to the cost's curvature, times growth: rho for the defects from the
  // terminal weight P (cost per state squared), and per node rho_k for the box from R times the
  // node's share of the time axis (the cost per control squared there). The multipliers
  // converge linearly, at a rate that improves with the penalty, and every outer iteration is
  // an inner solve of hundreds of LM iterations where a box binds; so the defects get a stiff
  // kDefectPenalty, which the inner normal equations still factor accurately (README, "Without
  // a closed form: verification": J_opt does not move against a softer one). The box keeps a
  // softer kBoundPenalty: its residuals switch on and off as controls reach the bound, and a
  // stiffer one makes the inner solves slower rather than the outer loop shorter.
  void SetPenalties(double growth) {
    const double terminal = (terminal_upper_.transpose() * terminal_upper_).norm();
    multipliers_.sqrt_penalty = std::sqrt(kDefectPenalty * growth * std::max(terminal, 1e-12));
    const double r = law_.control_weight().norm();
    const int nodes = num_intervals() + 1;
    multipliers_.sqrt_bound_penalty.resize(nodes);
    multipliers_.mu.resize(nodes * 2 * m, 0.0);
    for (int k = 0; k < nodes; ++k) {
      multipliers_.sqrt_bound_penalty[k] = std::sqrt(kBoundPenalty * growth * r * NodeShare(k));
    }
  }

  // Half the steps on either side of node k.
  double NodeShare(int k) const {
    const int nodes = num_intervals() + 1;
    const double before = k > 0 ? t_[k] - t_[k - 1] : 0.0;
    const double after = k + 1 < nodes ? t_[k + 1] - t_[k] : 0.0;
    return 0.5 * (before + after);
  }

  Problem problem_;
  ControlLaw<m> law_;
  internal::ControlCostRoot<m> control_;
  Eigen::Matrix<double, n, n> terminal_upper_;
  std::vector<double> t_;
  std::vector<double> x_;
  std::vector<double> v_;  // control variables, u = map(v)
  internal::MultiplierState multipliers_;
  bool use_dogleg_ = false;
  static constexpr int kLevenbergMarquardtIterations = 100;
  static constexpr double kDefectPenalty = 1e5;
  static constexpr double kBoundPenalty = 1e3;
};

namespace internal {

// The clipped LQR closed loop on the nodes of t by RK4 (u linear between the nodes' controls is
// not available before the next state, so each step holds u(x_k)), from x0; states that blow up
// end the guess, and the rest decays along the linear closed loop.
template <typename Problem>
void LqrGuess(const Problem& problem, const LqrResult& lqr, const std::vector<double>& t,
              const double* x0, std::vector<double>* x, std::vector<double>* u) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const ControlLimits<m> limits = GetControlLimits(problem);
  const ControlMap<m> identity{ControlLimits<m>()};  // u held constant over each step
  const int nodes = static_cast<int>(t.size());
  x->assign(nodes * n, 0.0);
  u->assign(nodes * m, 0.0);
  auto control = [&](const double* state, double* out) {
    for (int c = 0; c < m; ++c) {
      double v = 0;
      for (int i = 0; i < n; ++i) v -= lqr.k(c, i) * state[i];
      if (limits.type == ControlLimitType::kClip) {
        v = std::min(std::max(v, limits.lower[c]), limits.upper[c]);
      } else if (limits.type == ControlLimitType::kTanh) {
        v = limits.upper[c] * std::tanh(v / limits.upper[c]);
      }
      out[c] = v;
    }
  };
  std::copy(x0, x0 + n, x->begin());
  double scale = 0;
  for (int i = 0; i < n; ++i) scale = std::max(scale, std::abs(x0[i]));
  for (int k = 0; k < nodes; ++k) {
    double* xk = x->data() + k * n;
    control(xk, u->data() + k * m);
    if (k + 1 == nodes) break;
    double end[n], xs[4 * n], us[4 * m];
    Rk4Interval(problem, identity, t[k + 1] - t[k], xk, u->data() + k * m, u->data() + k * m,
                end, xs, us);
    bool bounded = true;
    for (int i = 0; i < n; ++i) bounded = bounded && std::abs(end[i]) <= 1e3 * (1 + scale);
    if (!bounded) {
      // The clipped LQR does not hold this start: decay linearly in time from here instead.
      for (int j = k + 1; j < nodes; ++j) {
        const double s = 1.0 - (t[j] - t[k]) / (t.back() - t[k]);
        for (int i = 0; i < n; ++i) (*x)[j * n + i] = s * xk[i];
        control(x->data() + j * n, u->data() + j * m);
      }
      return;
    }
    std::copy(end, end + n, x->data() + (k + 1) * n);
  }
}

// The time at which x^T P x along the clipped LQR closed loop falls to ratio of its start, or 0
// if it does not within max_horizon.
template <typename Problem>
double LqrDecayTime(const Problem& problem, const LqrResult& lqr, const double* x0,
                    double ratio, double max_horizon) {
  constexpr int n = Problem::kNumStates;
  const Eigen::Map<const Eigen::Matrix<double, n, 1>> start(x0);
  const double v0 = start.dot(lqr.p * start);
  if (!(v0 > 0)) return 0;
  // A twentieth of the linear closed loop's fastest time scale: enough to see the decay, which
  // needs no accuracy here.
  const double step = std::min(0.05 / std::max(lqr.closed_loop_norm, 1e-12), max_horizon / 100);
  std::vector<double> t = {0.0};
  double now = 0;
  std::vector<double> x(x0, x0 + n), u;
  while (now < max_horizon) {
    const std::vector<double> segment = {now, now + step};
    std::vector<double> xs, us;
    LqrGuess(problem, lqr, segment, x.data(), &xs, &us);
    now += step;
    x.assign(xs.begin() + n, xs.end());
    const Eigen::Map<const Eigen::Matrix<double, n, 1>> state(x.data());
    const double v = state.dot(lqr.p * state);
    if (!std::isfinite(v) || v > 1e12 * v0) return 0;
    if (v <= ratio * v0) return now;
  }
  return 0;
}

}  // namespace internal

// Relative difference of two first-mesh costs below which they are one local optimum: the inner
// solves stop at relative changes of 1e-15, and two optima of a Maxwell set differ by far more
// (1.3e-3 at the README's start).
constexpr double kSameFirstMeshOptimum = 1e-9;

// J_opt from x0 (see the header comment). guess, if given, replaces the clipped LQR start guess;
// lqr, if given, is the problem's (SolveLqr(problem)), which is otherwise solved here. With
// known_first_mesh_cost, another solve's first_mesh_cost from the same x0 and options, the solve
// stops after the first mesh when its optimum costs the same to kSameFirstMeshOptimum: a guess
// that leads to the known optimum costs one coarse solve, not the refinements.
template <typename Problem>
TrajectoryOptimum OptimizeTrajectory(const Problem& problem, const double* x0,
                                     const TrajectoryOptimizerOptions& options,
                                     const TrajectoryGuess* guess = nullptr,
                                     const LqrResult* given_lqr = nullptr,
                                     const double* known_first_mesh_cost = nullptr) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const auto start_time = std::chrono::steady_clock::now();
  TrajectoryOptimum result;
  if (!options.IsValid(&result.message)) return result;
  if (!ValidateProblem(problem, &result.message)) return result;
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(x0[i])) {
      result.message = "the start is not finite";
      return result;
    }
  }
  LqrResult solved;
  const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  if (!lqr.success) {
    result.message = "trajectory optimisation needs the LQR terminal cost: " + lqr.message;
    return result;
  }
  double x0_scale = 1;
  for (int i = 0; i < n; ++i) x0_scale = std::max(x0_scale, std::abs(x0[i]));

  double horizon = options.horizon;
  if (horizon <= 0) {
    horizon = internal::LqrDecayTime(problem, lqr, x0, options.terminal_ratio, options.max_horizon);
    // Where the clipped LQR does not bring x0 home, 20 of its slowest time constants.
    if (horizon <= 0) horizon = std::min(options.max_horizon, 20.0 / lqr.slowest_rate);
  }
  horizon = std::min(horizon, options.max_horizon);

  // The guess on a mesh: the given trajectory where it reaches, then the clipped LQR.
  auto make_guess = [&](const std::vector<double>& t, std::vector<double>* x,
                        std::vector<double>* u) {
    internal::LqrGuess(problem, lqr, t, x0, x, u);
    if (guess == nullptr || guess->t.size() < 2) return;
    const std::vector<double> gx = internal::Interpolate(guess->t, guess->x, n, t);
    const std::vector<double> gu = internal::Interpolate(guess->t, guess->u, m, t);
    int last = 0;
    while (last + 1 < static_cast<int>(t.size()) && t[last + 1] <= guess->t.back()) ++last;
    std::copy(gx.begin(), gx.begin() + (last + 1) * n, x->begin());
    std::copy(gu.begin(), gu.begin() + (last + 1) * m, u->begin());
    // Node 0 is held constant in the solve: it must be x0, whatever start the guess came from.
    std::copy(x0, x0 + n, x->begin());
    if (last + 1 < static_cast<int>(t.size())) {
      std::vector<double> tail_t(t.begin() + last, t.end());
      std::vector<double> tail_x, tail_u;
      internal::LqrGuess(problem, lqr, tail_t, &(*x)[last * n], &tail_x, &tail_u);
      std::copy(tail_x.begin(), tail_x.end(), x->begin() + last * n);
      std::copy(tail_u.begin(), tail_u.end(), u->begin() + last * m);
    }
  };

  auto solve = [&](std::vector<double> t, std::vector<double> x, std::vector<double> u,
                   std::vector<double> lambda, std::vector<double> mu_density,
                   std::unique_ptr<ShootingProblem<Problem>>* out) {
    auto shooting = std::make_unique<ShootingProblem<Problem>>(
        problem, lqr.p_root, std::move(t), std::move(x), std::move(u), std::move(lambda),
        std::move(mu_density));
    if (!shooting->Solve(options, x0_scale, &result.ceres_iterations, &result.message)) {
      return false;
    }
    VLOG(1) << "trajectory optimisation: T = " << shooting->t().back() << " s, "
            << shooting->num_intervals() << " intervals: J = " << shooting->Cost()
            << " (terminal " << [&] { double e = 0; shooting->Cost(&e); return e; }() << ")";
    *out = std::move(shooting);
    return true;
  };

  std::unique_ptr<ShootingProblem<Problem>> current;
  {
    const std::vector<double> t =
        internal::GeometricMesh(horizon, options.num_intervals, options.step_growth);
    std::vector<double> x, u;
    make_guess(t, &x, &u);
    if (!solve(t, x, u, {}, {}, &current)) return result;
  }
  // What a successful return reports of the current mesh.
  auto finish = [&]() {
    result.cost = current->Cost(&result.terminal_cost);
    result.horizon = current->t().back();
    result.num_intervals = current->num_intervals();
    result.max_defect = current->MaxDefect();
    result.success = true;
    result.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  };
  const double tolerance = options.tolerance;
  double cost = current->Cost();
  result.first_mesh_cost = cost;
  if (known_first_mesh_cost != nullptr &&
      std::abs(cost - *known_first_mesh_cost) <=
          kSameFirstMeshOptimum * std::abs(*known_first_mesh_cost)) {
    result.same_as_known = true;
    finish();
    return result;
  }
  // Refine until the mesh no longer matters.
  for (int r = 0; r < options.max_refinements; ++r) {
    const std::vector<double> t = internal::RefineMesh(current->t());
    std::unique_ptr<ShootingProblem<Problem>> finer;
    if (!solve(t, internal::Interpolate(current->t(), current->x(), n, t),
               internal::Interpolate(current->t(), current->u(), m, t),
               internal::Interpolate(std::vector<double>(current->t().begin(),
                                                         current->t().end() - 1),
                                     current->lambda(), n,
                                     std::vector<double>(t.begin(), t.end() - 1)),
               internal::Interpolate(current->t(), current->mu_density(), 2 * m, t), &finer)) {
      return result;
    }
    const double finer_cost = finer->Cost();
    result.step_change = std::abs(finer_cost - cost);
    current = std::move(finer);
    cost = finer_cost;
    ++result.refinements;
    if (result.step_change <= tolerance * cost) break;
  }
  // Then lengthen the horizon until the truncation no longer matters.
  for (int d = 0; d < options.max_horizon_doublings && horizon < options.max_horizon; ++d) {
    horizon = std::min(2 * horizon, options.max_horizon);
    const std::vector<double> t = internal::ExtendMesh(current->t(), horizon);
    const int old_nodes = static_cast<int>(current->t().size());
    std::vector<double> x, u;
    std::vector<double> tail_t(t.begin() + (old_nodes - 1), t.end());
    std::vector<double> tail_x, tail_u;
    internal::LqrGuess(problem, lqr, tail_t, &current->x()[(old_nodes - 1) * n], &tail_x,
                       &tail_u);
    x = current->x();
    u = current->u();
    x.insert(x.end(), tail_x.begin() + n, tail_x.end());
    u.insert(u.end(), tail_u.begin() + m, tail_u.end());
    std::unique_ptr<ShootingProblem<Problem>> longer;
    if (!solve(t, x, u, current->lambda(), current->mu_density(), &longer)) return result;
    const double longer_cost = longer->Cost();
    result.horizon_change = std::abs(longer_cost - cost);
    current = std::move(longer);
    cost = longer_cost;
    ++result.horizon_doublings;
    if (result.horizon_change <= tolerance * cost) break;
  }
  finish();
  const double step_change = std::isnan(result.step_change) ? 0.0 : result.step_change;
  const double horizon_change = std::isnan(result.horizon_change) ? 0.0 : result.horizon_change;
  result.error_estimate = step_change + horizon_change;
  result.converged = (options.max_refinements == 0 || step_change <= tolerance * result.cost) &&
                     (result.horizon_doublings == 0 || horizon_change <= tolerance * result.cost);
  result.t = current->t();
  result.x = current->x();
  result.u = current->u();
  return result;
}

}  // namespace xtfc

#endif  // XTFC_TRAJECTORY_OPTIMIZATION_H_
