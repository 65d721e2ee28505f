// Checking a learned controller where no closed form exists: against trajectory optimisation.
//
// For each start x0, Verify() computes
//   J_opt(x0)     the optimal cost by trajectory optimisation (trajectory_optimization.h), with
//                 its own error estimate; nothing in it depends on the value function,
//   V(x0)         the learned value,
//   J_learned(x0) the realised cost of the learned closed loop u = pi(x),
//   J_lqr(x0)     the realised cost of the LQR controller, limited like the problem's controls,
// and the statistics that say whether V is right (|V - J_opt| / J_opt) and whether the
// controller is (J_learned against J_opt and J_lqr). Realised costs integrate the closed loop
// by RK4 on the optimiser's final mesh, each interval cut into `substeps`, over twice its
// horizon, plus x(T)^T P x(T) for the tail; halving the substeps estimates their error.
//
// The optimum is local. Where the learned closed loop costs less than J_opt, the optimiser is
// run again from that trajectory and the better optimum kept (`reoptimized`); the value function
// is then only a start guess, never part of the optimum.
//
//   xtfc::PointMatrix starts = xtfc::SpreadPoints(lower, upper, 44, seed);  // corners first
//   xtfc::VerificationReport report = xtfc::Verify(problem, model, starts, options);
//   std::cout << report.summary.max_value_error;

#ifndef XTFC_VERIFICATION_H_
#define XTFC_VERIFICATION_H_

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include "Eigen/Core"
#include "xtfc/policy.h"
#include "xtfc/problem.h"
#include "xtfc/sampling.h"
#include "xtfc/simulation.h"
#include "xtfc/trajectory_optimization.h"
#include "xtfc/value_model.h"

namespace xtfc {

struct VerificationOptions {
  TrajectoryOptimizerOptions optimizer;
  // RK4 steps per optimiser mesh interval for the realised closed-loop costs. The mesh already
  // follows the trajectory's time scale; 8 put the RK4 error of a kinked (clipped) closed loop
  // near 1e-9 relative on the paper's problems.
  int substeps = 8;
  // A closed loop "converged" when x(T)^T P x(T) <= this times x0^T P x0 at the end of its
  // horizon (twice the optimiser's).
  double convergence_ratio = 1e-6;
  // Starts verified at once (each start is independent; results do not depend on it).
  int num_threads = 1;

  bool IsValid(std::string* error) const;
};

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct StartVerification {
  Eigen::VectorXd x0;
  bool optimizer_success = false;
  bool optimizer_converged = false;
  std::string optimizer_message;
  double j_opt = kNaN;
  double j_opt_error = kNaN;  // the optimiser's own error estimate
  double horizon = kNaN;
  int intervals = 0;
  bool reoptimized = false;  // the learned closed loop found a better local optimum
  double value = kNaN;       // V(x0)
  double value_error = kNaN;  // |V - J_opt| / J_opt
  double j_learned = kNaN;
  double j_learned_error = kNaN;  // substep-halving estimate
  bool learned_converged = false;
  double learned_gap = kNaN;  // (J_learned - J_opt) / J_opt
  double j_lqr = kNaN;
  bool lqr_converged = false;
  double lqr_gap = kNaN;  // (J_lqr - J_opt) / J_opt
  double seconds = 0;
};

struct VerificationSummary {
  int starts = 0;
  int verified = 0;            // starts whose optimiser succeeded and converged
  int optimizer_failures = 0;  // starts whose optimiser failed or did not converge
  int reoptimized = 0;
  double median_value_error = kNaN;
  double max_value_error = kNaN;
  double median_learned_gap = kNaN;
  double max_learned_gap = kNaN;
  double median_lqr_gap = kNaN;
  double max_lqr_gap = kNaN;
  // Starts whose learned closed loop did not converge, and whose cost exceeds the clipped LQR's
  // by more than kCostTieTolerance relative.
  int learned_not_converged = 0;
  int learned_worse_than_lqr = 0;
  double max_j_opt_error = kNaN;  // max of the optimiser's error estimate / J_opt
  double seconds = 0;
};

// Relative difference below which two realised costs count as equal: above the RK4 error of the
// realised costs (VerificationOptions::substeps).
constexpr double kCostTieTolerance = 1e-7;

struct VerificationReport {
  std::vector<StartVerification> starts;
  VerificationSummary summary;
};

namespace internal {

// A realised closed-loop cost.
struct RealisedCost {
  double cost = kNaN;        // running cost over [0, T] plus x(T)^T P x(T); inf if it blew up
  double error = kNaN;       // |cost - cost with half the substeps|
  bool converged = false;
  bool finite = false;
};

// RK4 of x' = A(x) + B(x) c(x) and the running cost on mesh t, each interval cut into substeps.
template <typename Problem, typename Controller>
double IntegrateClosedLoop(const Problem& problem, const Controller& controller,
                           const ControlLaw<Problem::kNumControls>& law,
                           const std::vector<double>& t, int substeps, const double* x0,
                           double* final_state, bool* finite) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  // The state and the accumulated cost, integrated together.
  auto rhs = [&](const double* s, double* ds) {
    double u[m];
    controller(s, u);
    Dynamics(problem, s, u, ds);
    ds[n] = problem.StateCost(s) + law.Cost(u);
  };
  double s[n + 1];
  std::copy(x0, x0 + n, s);
  s[n] = 0;
  *finite = true;
  for (size_t k = 0; k + 1 < t.size() && *finite; ++k) {
    const double h = (t[k + 1] - t[k]) / substeps;
    for (int j = 0; j < substeps; ++j) {
      double k1[n + 1], k2[n + 1], k3[n + 1], k4[n + 1], y[n + 1];
      rhs(s, k1);
      for (int i = 0; i <= n; ++i) y[i] = s[i] + 0.5 * h * k1[i];
      rhs(y, k2);
      for (int i = 0; i <= n; ++i) y[i] = s[i] + 0.5 * h * k2[i];
      rhs(y, k3);
      for (int i = 0; i <= n; ++i) y[i] = s[i] + h * k3[i];
      rhs(y, k4);
      for (int i = 0; i <= n; ++i) s[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    for (int i = 0; i <= n; ++i) *finite = *finite && std::isfinite(s[i]);
  }
  std::copy(s, s + n, final_state);
  return s[n];
}

template <typename Problem, typename Controller>
RealisedCost ClosedLoopCost(const Problem& problem, const Controller& controller,
                            const LqrTerminal& lqr, const std::vector<double>& t, int substeps,
                            const double* x0, double convergence_ratio) {
  constexpr int n = Problem::kNumStates;
  const ControlLaw<Problem::kNumControls> law = MakeControlLaw(problem);
  const Eigen::Map<const Eigen::Matrix<double, n, 1>> start(x0);
  RealisedCost out;
  Eigen::Matrix<double, n, 1> end;
  bool finite = false;
  const double fine =
      IntegrateClosedLoop(problem, controller, law, t, substeps, x0, end.data(), &finite);
  // A closed loop that blows up costs infinitely much.
  out.cost = std::numeric_limits<double>::infinity();
  if (!finite) return out;
  const double tail = end.dot(lqr.p * end);
  out.finite = std::isfinite(tail);
  out.cost = fine + tail;
  out.converged = tail <= convergence_ratio * start.dot(lqr.p * start);
  if (substeps >= 2) {
    Eigen::Matrix<double, n, 1> coarse_end;
    bool coarse_finite = false;
    const double coarse = IntegrateClosedLoop(problem, controller, law, t, substeps / 2, x0,
                                              coarse_end.data(), &coarse_finite);
    out.error = coarse_finite ? std::abs(coarse + coarse_end.dot(lqr.p * coarse_end) - out.cost)
                              : kNaN;
  }
  return out;
}

// The closed loop sampled on the nodes of t, as a start guess for the optimiser.
template <typename Problem, typename Controller>
TrajectoryGuess ClosedLoopGuess(const Problem& problem, const Controller& controller,
                                const std::vector<double>& t, int substeps, const double* x0) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const ControlLaw<m> law = MakeControlLaw(problem);
  TrajectoryGuess guess;
  guess.t = t;
  guess.x.assign(x0, x0 + n);
  std::vector<double> x(x0, x0 + n);
  for (size_t k = 0; k < t.size(); ++k) {
    double u[m];
    controller(x.data(), u);
    guess.u.insert(guess.u.end(), u, u + m);
    if (k + 1 == t.size()) break;
    const std::vector<double> step = {t[k], t[k + 1]};
    double end[n];
    bool finite = false;
    IntegrateClosedLoop(problem, controller, law, step, substeps, x.data(), end, &finite);
    if (!finite) {
      guess.t.resize(k + 1);
      return guess;
    }
    x.assign(end, end + n);
    guess.x.insert(guess.x.end(), end, end + n);
  }
  return guess;
}

// The LQR law u = -K x, limited like the problem's controls (simulation.h's LqrController).
template <int n, int m>
struct LimitedLqr {
  Eigen::MatrixXd k;
  ControlLimits<m> limits;
  void operator()(const double* x, double* u) const {
    for (int c = 0; c < m; ++c) {
      double v = 0;
      for (int i = 0; i < n; ++i) v -= k(c, i) * x[i];
      if (limits.type == ControlLimitType::kClip) {
        v = std::min(std::max(v, limits.lower[c]), limits.upper[c]);
      } else if (limits.type == ControlLimitType::kTanh) {
        v = limits.upper[c] * std::tanh(v / limits.upper[c]);
      }
      u[c] = v;
    }
  }
};

// Statistics over the starts (verification.cc).
VerificationSummary Summarize(const std::vector<StartVerification>& starts);

template <typename Problem>
StartVerification VerifyStart(const Problem& problem, const Policy<Problem>& policy,
                              const LqrTerminal& lqr, const double* x0,
                              const VerificationOptions& options) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const auto start_time = std::chrono::steady_clock::now();
  StartVerification out;
  out.x0 = Eigen::Map<const Eigen::VectorXd>(x0, n);
  out.value = policy.Value(x0);
  TrajectoryOptimum opt = OptimizeTrajectory(problem, x0, options.optimizer);
  out.optimizer_success = opt.success;
  out.optimizer_message = opt.message;
  const auto learned = [&policy](const double* x, double* u) { policy.Control(x, u); };
  const LimitedLqr<n, m> lqr_law{lqr.k, GetControlLimits(problem)};
  if (opt.success) {
    // The closed loops run over twice the optimiser's horizon: slower controllers need longer
    // to come home, and the tail x^T P x is only right near the origin.
    const std::vector<double> mesh = ExtendMesh(opt.t, 2 * opt.horizon);
    RealisedCost learned_cost = ClosedLoopCost(problem, learned, lqr, mesh, options.substeps, x0,
                                               options.convergence_ratio);
    // Beating the optimum by more than its own error bar means the optimiser sits in a local
    // minimum the learned closed loop avoids.
    if (learned_cost.finite &&
        learned_cost.cost < opt.cost - 2 * opt.error_estimate - kCostTieTolerance * opt.cost) {
      const TrajectoryGuess guess =
          ClosedLoopGuess(problem, learned, opt.t, options.substeps, x0);
      TrajectoryOptimum better = OptimizeTrajectory(problem, x0, options.optimizer, &guess);
      if (better.success && better.cost < opt.cost) {
        opt = std::move(better);
        out.reoptimized = true;
      }
    }
    out.optimizer_converged = opt.converged;
    out.j_opt = opt.cost;
    out.j_opt_error = opt.error_estimate;
    out.horizon = opt.horizon;
    out.intervals = opt.num_intervals;
    out.j_learned = learned_cost.cost;
    out.j_learned_error = learned_cost.error;
    out.learned_converged = learned_cost.converged;
    const RealisedCost lqr_cost = ClosedLoopCost(problem, lqr_law, lqr, mesh, options.substeps,
                                                 x0, options.convergence_ratio);
    out.j_lqr = lqr_cost.cost;
    out.lqr_converged = lqr_cost.converged;
    if (out.j_opt > 0) {
      out.value_error = std::abs(out.value - out.j_opt) / out.j_opt;
      out.learned_gap = (out.j_learned - out.j_opt) / out.j_opt;
      out.lqr_gap = (out.j_lqr - out.j_opt) / out.j_opt;
    }
  }
  out.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  return out;
}

}  // namespace internal

// Verifies the learned model at every row of starts. On bad options or a problem without an
// LQR terminal cost every start reports the optimiser's message and the summary counts them as
// failures.
template <typename Problem>
VerificationReport Verify(const Problem& problem, const ValueModel& model,
                          const PointMatrix& starts, const VerificationOptions& options) {
  const auto start_time = std::chrono::steady_clock::now();
  VerificationReport report;
  const int count = static_cast<int>(starts.rows());
  report.starts.resize(count);
  std::string error;
  const internal::LqrTerminal lqr = internal::TerminalFromLqr(Linearize(problem));
  if (!options.IsValid(&error) || !lqr.success) {
    for (int s = 0; s < count; ++s) {
      report.starts[s].x0 = starts.row(s).transpose();
      report.starts[s].optimizer_message = lqr.success ? error : "LQR: " + lqr.message;
    }
    report.summary = internal::Summarize(report.starts);
    return report;
  }
  const Policy<Problem> policy(problem, model);
  std::atomic<int> next{0};
  auto worker = [&]() {
    for (int s = next++; s < count; s = next++) {
      report.starts[s] = internal::VerifyStart(problem, policy, lqr, starts.row(s).data(), options);
    }
  };
  const int threads = std::max(1, std::min(options.num_threads, count));
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(worker);
  worker();
  for (std::thread& thread : pool) thread.join();
  report.summary = internal::Summarize(report.starts);
  report.summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  return report;
}

}  // namespace xtfc

#endif  // XTFC_VERIFICATION_H_
