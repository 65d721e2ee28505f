// Values from the closed loop itself: the realised cost-to-go along simulated trajectories.
//
// The HJB residual fixes V only through its derivatives: V(x0) is the residual integrated along
// the closed loop from x0, so a residual of 1e-3 that keeps one sign along a trajectory moves V by
// its integral. Under hard limits, where the fit stalls at such a residual, V is then off by
// 1e-3 relative although the controller, which depends on V's gradient alone, is within 1e-7 of
// the optimum. The policy's own realised cost is a second-order accurate value: a policy error
// of e changes the cost by O(e^2). So the states along simulated closed-loop trajectories, each
// with its realised cost-to-go, are value data, and fitting V to them next to the HJB residual
// (SolverOptions::rollouts) is approximate policy iteration with the simulated evaluation.
//
//   xtfc::RolloutCosts data =
//       xtfc::SampleRolloutCosts(problem, model, lower, upper, options, seed);
//   // data.points (K x n), data.costs (K): V(data.points.row(k)) should equal data.costs[k].

#ifndef XTFC_ROLLOUT_COSTS_H_
#define XTFC_ROLLOUT_COSTS_H_

#include <algorithm>
#include <atomic>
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

struct RolloutOptions {
  // Closed-loop starts spread over the domain (SpreadPoints: its corners first). 0 turns the
  // rollout fit off. The worst verified V error falls with more starts; the README ("Accuracy
  // where no closed form exists") has the measurement behind 200.
  int starts = 200;
  // Fits in all; each simulates the last model's closed loop and refits. A fit is kept only if
  // V and its closed loop agree better afterwards (see Solve).
  int rounds = 3;
  // The data residuals are weight * rms(r) * (V(x_k) - J_k) / J_k, over the K states: relative
  // value errors, at the scale of the HJB residuals and with the same total weight times
  // weight^2. Where the features cannot make both residuals zero, the larger weight wins: the
  // value data should, since they carry what the HJB residual misses (the README compares 100
  // with 10 on the pendulum).
  double weight = 100;
  // States kept per trajectory, where its cost-to-go has fallen to J0, J0 q, J0 q^2, ... with
  // q^(per_trajectory - 1) = 1e-3: from the start to deep inside the linear region, where the
  // Hessian constraint already pins V.
  int per_trajectory = 12;
  // RK4 intervals of each run over 20 time constants of the LQR closed loop (a geometric mesh,
  // fine near the start), each cut in two.
  int intervals = 800;
  // Threads for the runs (the result does not depend on it).
  int num_threads = 2;
  // No fit while V already agrees with its closed loop's realised cost, relative, to this at
  // the worst start and to a tenth of it at the median, with no run lost: the fit trades HJB
  // residual for that agreement, and there is none left to buy (the fits that help end near
  // 1e-4 at the median and 1e-3 at the worst). 0: always fit.
  double tolerance = 1e-3;
  bool IsValid(std::string* error) const;
};

struct RolloutCosts {
  int trajectories = 0;
  int unsettled = 0;  // runs that diverged, left the bound, or had not come home: not used
  PointMatrix points;
  Eigen::VectorXd costs;
  // |J - V(x0)| / J over the settled runs' starts: how well V agrees with its own closed loop.
  double median_gap = 0;
  double max_gap = 0;
};

namespace internal {

// A run has come home when x(T)^T P x(T) is at most this share of its start's: the tail's LQR
// value then differs from V* by O(|x(T)|^3), far below the data's accuracy.
constexpr double kRolloutSettled = 1e-6;

// One run's kept states (row after row) and their costs-to-go; settled false if unusable.
struct RolloutRun {
  bool settled = false;
  double gap = 0;
  std::vector<double> states;
  std::vector<double> costs;
};

template <typename Problem, typename Control>
RolloutRun Rollout(const Problem& problem, const Control& control, const ValueModel& model,
                   const Eigen::MatrixXd& p, const std::vector<double>& mesh, const double* x0,
                   double bound, int per_trajectory) {
  constexpr int n = Problem::kNumStates;
  RolloutRun result;
  const Trajectory run = SimulateOnMesh(problem, control, x0, mesh, 2, bound);
  const Eigen::Map<const Eigen::Matrix<double, n, 1>> start(x0);
  const double start_lqr = start.dot(p * start);
  if (!run.completed || !(start_lqr > 0)) return result;
  const Eigen::Map<const Eigen::Matrix<double, n, 1>> end(run.final_state(n));
  const double tail = end.dot(p * end);
  if (!(tail <= kRolloutSettled * start_lqr)) return result;
  const double total = run.cost.back() + tail;
  result.settled = true;
  result.gap = std::abs(total - model.Value(x0)) / total;
  // Cost-to-go thresholds total q^k, q^(per - 1) = 1e-3: the first node at or below each.
  const int per = std::max(1, per_trajectory);
  const double ratio = per > 1 ? std::pow(1e-3, 1.0 / (per - 1)) : 1.0;
  double threshold = total;
  for (size_t k = 0; k < run.t.size() && threshold >= 0.999e-3 * total; ++k) {
    const double to_go = total - run.cost[k];
    if (to_go > threshold) continue;
    result.states.insert(result.states.end(), &run.x[k * n], &run.x[k * n] + n);
    result.costs.push_back(to_go);
    while (threshold >= to_go && per > 1) threshold *= ratio;
    if (per == 1) break;
  }
  return result;
}

}  // namespace internal

// The rollouts' horizon: 20 time constants of the LQR closed loop's slowest mode (a limited
// closed loop's saturated arcs take longer than the linear decay). lqr must be a success.
inline double RolloutHorizon(const LqrResult& lqr) { return 20.0 / lqr.slowest_rate; }

// Simulates the model's closed loop from options.starts points spread over [lower, upper] and
// returns the states along each settled run with their realised cost-to-go, plus the LQR
// value x(T)^T P x(T) of what is left at the end. A run counts as unsettled when x(T)^T P x(T)
// is above kRolloutSettled of its start's, or it leaves 3x the box. Without an LQR solution (no
// time scale) nothing is sampled. Runs are split over options.num_threads; the result does not
// depend on it.
template <typename Problem>
RolloutCosts SampleRolloutCosts(const Problem& problem, const ValueModel& model,
                                const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                                const RolloutOptions& options, uint64_t seed,
                                const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  RolloutCosts data;
  LqrResult solved;
  const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  if (!lqr.success || options.starts < 1) return data;
  const double horizon = RolloutHorizon(lqr);
  const std::vector<double> mesh = internal::GeometricMesh(horizon, options.intervals, 10);
  const PointMatrix starts = SpreadPoints(lower, upper, options.starts, seed);
  const Policy<Problem> policy(problem, model);
  // The one-pass evaluation: the closed loop only needs u.
  auto control = [&policy](const double* x, double* u) { policy.Evaluate(x, u); };
  const double bound = 3 * std::max(lower.cwiseAbs().maxCoeff(), upper.cwiseAbs().maxCoeff());
  const int count = static_cast<int>(starts.rows());
  std::vector<internal::RolloutRun> runs(count);
  std::atomic<int> next{0};
  auto worker = [&]() {
    for (int s = next++; s < count; s = next++) {
      runs[s] = internal::Rollout(problem, control, model, lqr.p, mesh, starts.row(s).data(),
                                  bound, options.per_trajectory);
    }
  };
  const int threads = std::max(1, std::min(options.num_threads, count));
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(worker);
  worker();
  for (std::thread& thread : pool) thread.join();

  std::vector<double> states, costs, gaps;
  for (const internal::RolloutRun& run : runs) {
    ++data.trajectories;
    if (!run.settled) {
      ++data.unsettled;
      continue;
    }
    gaps.push_back(run.gap);
    states.insert(states.end(), run.states.begin(), run.states.end());
    costs.insert(costs.end(), run.costs.begin(), run.costs.end());
  }
  const int kept = static_cast<int>(costs.size());
  data.points = Eigen::Map<const PointMatrix>(states.data(), kept, n);
  data.costs = Eigen::Map<const Eigen::VectorXd>(costs.data(), kept);
  if (!gaps.empty()) {
    data.max_gap = *std::max_element(gaps.begin(), gaps.end());
    data.median_gap = internal::Median(gaps);
  }
  return data;
}

}  // namespace xtfc

#endif  // XTFC_ROLLOUT_COSTS_H_
