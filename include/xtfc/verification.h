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
// The optimum is local. The optimiser runs again from the learned closed loop's trajectory and
// the better optimum is kept (`reoptimized`); the value function is then only a start guess,
// never part of the optimum. With options.neighbours each start is also solved from its nearest
// starts' optimal trajectories (continuation, `continued`).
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
#include <optional>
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
  // Run the optimiser a second time from the learned closed loop at every start, and keep the
  // lower optimum (false: only where that loop costs less than J_opt). It catches local optima
  // near a Maxwell set (README, "The optimum is local: a Maxwell set"), for a second solve per
  // start.
  bool learned_guess = true;
  // Continuation from neighbours: after the first pass, each start is solved again from the
  // optimal trajectories of its `neighbours` nearest starts (distance in units of the starts'
  // spread along each axis), and the lowest optimum is kept beyond J_opt's error bar. Passes
  // repeat from the neighbours whose optimum moved, until none moves or after
  // continuation_passes. A trajectory family that one start's guesses miss is then found from
  // any start that reached it: the sweep that located the Maxwell set (README, "The optimum is
  // local: a Maxwell set"). It costs up to `neighbours` solves per start and pass. 0: off.
  int neighbours = 0;
  int continuation_passes = 3;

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
  bool reoptimized = false;  // the learned closed loop's guess found a lower local optimum
  // A neighbour's optimal trajectory found a lower local optimum (VerificationOptions::neighbours).
  bool continued = false;
  // The other local optimum's cost where the two solves (LQR guess, learned loop's guess) both
  // converged to costs further apart than twice J_opt's error bar: evidence of a Maxwell set
  // (two optimal trajectory families, V* kinked) near x0. NaN where they agree or one failed.
  // With continuation, the last optimum that a lower one replaced.
  double other_optimum = kNaN;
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
  int continued = 0;   // starts whose optimum came from a neighbour's trajectory
  int two_optima = 0;  // starts with an other_optimum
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
  // The largest (J_learned - J_lqr) / J_lqr over the verified starts whose learned loop converged:
  // by how much "worse than LQR" is worse (negative where the learned loop is better everywhere).
  double max_excess_over_lqr = kNaN;
  // Where the largest V error and the largest excess over the LQR are: indices into the starts
  // (the CSV's id), -1 without one.
  int worst_value_start = -1;
  int worst_excess_start = -1;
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

// How close the model's own basis can come to J_opt, apart from how it was trained: beta refitted
// by ridge least squares to J_opt at the verified starts, the fixed features and quadratic part
// kept, on the relative errors |V - J_opt| / J_opt that verification reports. One start in
// holdout_every is held out, drawn from seed: a stride through a Halton set (SpreadPoints) would
// pick a slab of the box, and the held-out error would be extrapolation. The damping is chosen by
// leave-one-out cross-validation on the fitted starts alone, so the held-out starts judge a refit
// they did not choose. Held-out errors near the trained model's say that the basis limits V, and
// more or steeper features (not more training) would move it; errors well below say that the
// training does. The refit sees only the starts, fewer than the HJB's collocation points, so its
// held-out error bounds the basis' own from above.
//
// Beside the model's own features, fresh bases of other sizes can be refitted on the same split
// (sizes): N features drawn as the model's were (its activation, slope, weight and bias scales,
// origin constraint and quadratic part, over the box lower..upper its features were drawn for)
// from a seed derived from seed and N. Their held-out errors against N say how large a basis V
// needs before any training is paid for; each is data-limited once N nears the fitted starts.
// The largest fresh basis: its fitted rows are one dense matrix, starts x neurons.
constexpr int kMaxBasisSize = 10000;

struct BasisFitOptions {
  int holdout_every = 4;  // one start in holdout_every is held out
  uint64_t seed = 0;
  std::vector<int> sizes;  // fresh bases to refit, in neurons; none by default
  Eigen::VectorXd lower, upper;  // the model's domain; needed with sizes

  bool IsValid(std::string* error) const;
};

// One basis refitted to J_opt (the model's own, or a fresh one of num_hidden neurons).
struct BasisRefit {
  int num_hidden = 0;
  bool success = false;
  std::string message;  // why not, when not
  // The damping chosen, relative to the largest squared singular value of the fitted rows
  // (columns scaled to unit norm), from the powers of ten 1e-28 .. 1.
  double damping = kNaN;
  // |V - J_opt| / J_opt of the refit on the starts it was fitted to, and on the held-out ones.
  double fitted_median = kNaN;
  double fitted_max = kNaN;
  double held_out_median = kNaN;
  double held_out_max = kNaN;
};

struct BasisFitReport {
  bool success = false;
  std::string message;  // why not, when not
  int fitted = 0;
  int held_out = 0;
  BasisRefit refit;  // the model's own features
  // The trained model's own errors on the same held-out starts.
  double model_median = kNaN;
  double model_max = kNaN;
  // The fresh bases of BasisFitOptions::sizes, in its order, on the same split.
  std::vector<BasisRefit> sizes;
};

BasisFitReport FitBasisToOptimum(const ValueModel& model, const VerificationReport& report,
                                 const BasisFitOptions& options = BasisFitOptions());

namespace internal {

// A realised closed-loop cost.
struct RealisedCost {
  double cost = kNaN;        // running cost over [0, T] plus x(T)^T P x(T); inf if it blew up
  double error = kNaN;       // |cost - cost with half the substeps|
  bool converged = false;
  bool finite = false;
};

// The closed loop's realised cost on mesh t (SimulateOnMesh), with the tail x(T)^T P x(T). A
// run that blows up or leaves |x|_inf <= bound costs infinitely much.
template <typename Problem, typename Controller>
RealisedCost ClosedLoopCost(const Problem& problem, const Controller& controller,
                            const LqrResult& lqr, const std::vector<double>& t, int substeps,
                            const double* x0, double convergence_ratio, double bound) {
  constexpr int n = Problem::kNumStates;
  const Eigen::Map<const Eigen::Matrix<double, n, 1>> start(x0);
  RealisedCost out;
  out.cost = std::numeric_limits<double>::infinity();
  auto cost_of = [&](int steps, bool* ok) {
    const Trajectory run = SimulateOnMesh(problem, controller, x0, t, steps, bound);
    *ok = run.completed;
    if (!run.completed) return std::numeric_limits<double>::infinity();
    const Eigen::Map<const Eigen::Matrix<double, n, 1>> end(run.final_state(n));
    const double tail = end.dot(lqr.p * end);
    out.converged = tail <= convergence_ratio * start.dot(lqr.p * start);
    return run.cost.back() + tail;
  };
  bool ok = false;
  const double coarse = cost_of(substeps / 2, &ok);
  const double fine = cost_of(substeps, &out.finite);
  if (!out.finite) return out;
  out.cost = fine;
  out.error = ok ? std::abs(fine - coarse) : kNaN;
  return out;
}

// A trajectory as an optimiser's start guess.
inline TrajectoryGuess GuessFrom(const Trajectory& run) {
  return TrajectoryGuess{run.t, run.x, run.u};
}

// Statistics over the starts (verification.cc).
VerificationSummary Summarize(const std::vector<StartVerification>& starts);

// For each row of starts, the k nearest other rows, nearest first (distance in units of the
// rows' range along each axis; ties by index).
std::vector<std::vector<int>> NearestStarts(const PointMatrix& starts, int k);

// Calls work(s) for s = 0 .. count - 1 on threads threads.
template <typename Work>
void ForEachStart(int count, int threads, const Work& work) {
  std::atomic<int> next{0};
  auto worker = [&]() {
    for (int s = next++; s < count; s = next++) work(s);
  };
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(worker);
  worker();
  for (std::thread& thread : pool) thread.join();
}

// The relative errors of V, the learned loop and the LQR loop against out->j_opt.
inline void SetGaps(StartVerification* out) {
  if (!(out->j_opt > 0)) return;
  out->value_error = std::abs(out->value - out->j_opt) / out->j_opt;
  out->learned_gap = (out->j_learned - out->j_opt) / out->j_opt;
  out->lqr_gap = (out->j_lqr - out->j_opt) / out->j_opt;
}

// At most this many intervals of an optimum are kept as a neighbour's guess: the optimiser's
// first mesh, onto which a guess is interpolated, has options.optimizer.num_intervals (100).
constexpr int kGuessIntervals = 256;

// A start's optimum as continuation keeps it: its trajectory as a neighbour's guess, and its cost
// on the first mesh, against which another guess's solve is screened.
struct KeptOptimum {
  TrajectoryGuess trajectory;
  double first_mesh_cost = kNaN;
};

// opt as kept: its trajectory every k-th node and the last, at most kGuessIntervals intervals.
KeptOptimum Keep(const TrajectoryOptimum& opt, int n, int m);

// Solves at x0 from guess and keeps a converged optimum lower than out->j_opt beyond its error
// bar, recording the replaced one as out->other_optimum; returns whether it did (*kept then holds
// the new optimum). A guess that leads to *kept's optimum stops after the first mesh.
template <typename Problem>
bool ReoptimizeFrom(const Problem& problem, const LqrResult& lqr, const TrajectoryGuess& guess,
                    const VerificationOptions& options, StartVerification* out,
                    KeptOptimum* kept) {
  const TrajectoryOptimum better =
      OptimizeTrajectory(problem, out->x0.data(), options.optimizer, &guess, &lqr,
                         std::isnan(kept->first_mesh_cost) ? nullptr : &kept->first_mesh_cost);
  if (better.same_as_known || !better.success || !better.converged) return false;
  const double bar = 2 * std::max(out->j_opt_error, better.error_estimate) +
                     kCostTieTolerance * out->j_opt;
  if (!(better.cost < out->j_opt - bar)) return false;
  out->other_optimum = out->j_opt;
  out->j_opt = better.cost;
  out->j_opt_error = better.error_estimate;
  out->horizon = better.horizon;
  out->intervals = better.num_intervals;
  SetGaps(out);
  *kept = Keep(better, Problem::kNumStates, Problem::kNumControls);
  return true;
}

// optimum, if given, gets the start's optimum for continuation.
template <typename Problem>
StartVerification VerifyStart(const Problem& problem, const Policy<Problem>& policy,
                              const LqrResult& lqr, const double* x0,
                              const VerificationOptions& options,
                              KeptOptimum* optimum = nullptr) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const auto start_time = std::chrono::steady_clock::now();
  StartVerification out;
  out.x0 = Eigen::Map<const Eigen::VectorXd>(x0, n);
  out.value = policy.Value(x0);
  TrajectoryOptimum opt = OptimizeTrajectory(problem, x0, options.optimizer, nullptr, &lqr);
  out.optimizer_success = opt.success;
  out.optimizer_message = opt.message;
  const auto learned = [&policy](const double* x, double* u) { policy.Evaluate(x, u); };
  const LimitedLqr<n, m> lqr_law{lqr.k, GetControlLimits(problem)};
  // A closed loop that strays beyond 1e3 times the start's scale has diverged.
  double bound = 1;
  for (int i = 0; i < n; ++i) bound = std::max(bound, std::abs(x0[i]));
  bound *= 1e3;
  if (opt.success) {
    // The closed loops run over twice the optimiser's horizon: slower controllers need longer
    // to come home, and the tail x^T P x is only right near the origin.
    const std::vector<double> mesh = ExtendMesh(opt.t, 2 * opt.horizon);
    RealisedCost learned_cost = ClosedLoopCost(problem, learned, lqr, mesh, options.substeps, x0,
                                               options.convergence_ratio, bound);
    // Near a Maxwell set (two optimal trajectories of equal cost) the LQR guess can lead to the
    // other family's local optimum, converged in mesh and horizon and still above V*; the
    // learned closed loop, whose cost may be higher than both, often leads to the right one.
    // So the optimiser runs again from it, always (options.learned_guess) or where it beats
    // J_opt by more than J_opt's own error bar; a lower optimum is kept beyond that bar.
    const bool cheaper =
        learned_cost.finite &&
        learned_cost.cost < opt.cost - 2 * opt.error_estimate - kCostTieTolerance * opt.cost;
    if (cheaper || (options.learned_guess && learned_cost.finite)) {
      const TrajectoryGuess guess =
          GuessFrom(SimulateOnMesh(problem, learned, x0, opt.t, options.substeps, bound));
      // A guess that leads back to the first solve's optimum stops after the first mesh.
      TrajectoryOptimum better =
          OptimizeTrajectory(problem, x0, options.optimizer, &guess, &lqr,
                             opt.success ? &opt.first_mesh_cost : nullptr);
      const double bar = cheaper ? 0 : 2 * opt.error_estimate + kCostTieTolerance * opt.cost;
      const double apart = 2 * std::max(opt.error_estimate, better.error_estimate) +
                           kCostTieTolerance * opt.cost;
      if (opt.converged && better.success && better.converged &&
          std::abs(better.cost - opt.cost) > apart) {
        out.other_optimum = std::max(better.cost, opt.cost);
      }
      if (!better.same_as_known && better.success && better.cost < opt.cost - bar) {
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
                                                 x0, options.convergence_ratio, bound);
    out.j_lqr = lqr_cost.cost;
    out.lqr_converged = lqr_cost.converged;
    SetGaps(&out);
    if (optimum != nullptr) *optimum = Keep(opt, n, m);
  }
  out.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  return out;
}

}  // namespace internal

// Verifies the learned model at every row of starts. On bad options or a problem without an
// LQR terminal cost every start reports the optimiser's message and the summary counts them as
// failures. lqr, if given, is the problem's (SolveLqr(problem)), which is otherwise solved here.
template <typename Problem>
VerificationReport Verify(const Problem& problem, const ValueModel& model,
                          const PointMatrix& starts, const VerificationOptions& options,
                          const LqrResult* given_lqr = nullptr) {
  const auto start_time = std::chrono::steady_clock::now();
  VerificationReport report;
  const int count = static_cast<int>(starts.rows());
  report.starts.resize(count);
  std::string error;
  LqrResult solved;
  const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  if (!options.IsValid(&error) || !lqr.success) {
    for (int s = 0; s < count; ++s) {
      report.starts[s].x0 = starts.row(s).transpose();
      report.starts[s].optimizer_message = lqr.success ? error : "LQR: " + lqr.message;
    }
    report.summary = internal::Summarize(report.starts);
    return report;
  }
  const Policy<Problem> policy(problem, model);
  const bool continuation = options.neighbours > 0 && count > 1;
  std::vector<internal::KeptOptimum> optima(continuation ? count : 0);
  const int threads = std::max(1, std::min(options.num_threads, count));
  internal::ForEachStart(count, threads, [&](int s) {
    report.starts[s] = internal::VerifyStart(problem, policy, lqr, starts.row(s).data(), options,
                                             continuation ? &optima[s] : nullptr);
  });
  if (continuation) {
    const std::vector<std::vector<int>> near = internal::NearestStarts(starts, options.neighbours);
    // Continuation only replaces a verified optimum by another, so this holds through the passes.
    std::vector<char> verified(count);
    for (int s = 0; s < count; ++s) {
      verified[s] = report.starts[s].optimizer_success && report.starts[s].optimizer_converged;
    }
    // Which starts' optima moved in the last pass: all of them before the first.
    std::vector<char> moved(count, 1);
    for (int pass = 0; pass < options.continuation_passes; ++pass) {
      // Each pass reads the last pass's optima and collects the new ones apart, so its result
      // does not depend on the order or the threads.
      std::vector<std::optional<internal::KeptOptimum>> updated(count);
      internal::ForEachStart(count, threads, [&](int s) {
        if (!verified[s]) return;
        const auto solve_start = std::chrono::steady_clock::now();
        internal::KeptOptimum mine = optima[s];
        for (int k : near[s]) {
          if (!moved[k] || !verified[k]) continue;
          if (internal::ReoptimizeFrom(problem, lqr, optima[k].trajectory, options,
                                       &report.starts[s], &mine)) {
            report.starts[s].continued = true;
            updated[s] = mine;
          }
        }
        report.starts[s].seconds += std::chrono::duration<double>(
                                        std::chrono::steady_clock::now() - solve_start)
                                        .count();
      });
      bool any = false;
      for (int s = 0; s < count; ++s) {
        moved[s] = updated[s].has_value();
        if (moved[s]) optima[s] = std::move(*updated[s]);
        any = any || moved[s];
      }
      if (!any) break;
    }
  }
  report.summary = internal::Summarize(report.starts);
  report.summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  return report;
}

}  // namespace xtfc

#endif  // XTFC_VERIFICATION_H_
