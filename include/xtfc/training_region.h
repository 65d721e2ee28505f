// Where the HJB is enforced: the domain of interest, and the states its closed loops visit.
//
// V(x0) is the cost along the optimal trajectory from x0, so it is determined by the HJB along
// that whole trajectory. From starts near the edge of the domain the trajectory can leave the
// box (the torque-limited pendulum from x1 = 1.41, x2 = 1.8 cannot stop before x1 = pi/2), and
// where the HJB is not enforced, V is whatever the features extrapolate. The box alone is then
// not a well-posed region: its own corners have trajectories that leave it, and a larger box has
// larger corners. The set of states that trajectories from the domain visit is: every trajectory
// from it stays in it.
//
// So the training region is the domain plus that tube, found from the learned closed loop:
// solve on the domain, simulate the learned closed loop from the domain's boundary (its corners
// first), and add collocation points around every state visited outside the domain; solve
// again on the union, and repeat while the closed loop still leaves the region. The training
// box is the bounding box of the collocation points; it scales the features' inputs.
//
//   xtfc::TrainingRegionOptions region;             // in SolverOptions::region
//   xtfc::TrajectoryTube tube = xtfc::SampleTrajectoryTube(problem, model, domain_lower,
//                                                          domain_upper, region, count, seed);

#ifndef XTFC_TRAINING_REGION_H_
#define XTFC_TRAINING_REGION_H_

#include <algorithm>
#include <atomic>
#include <cmath>
#include <random>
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

enum class TrainingRegion {
  kDomain,        // the problem's domain box only
  kTrajectories,  // the domain and the states its learned closed loops visit outside it
};

// "domain" or "trajectories" (case-insensitive).
bool StringToTrainingRegion(std::string value, TrainingRegion* region);
const char* TrainingRegionToString(TrainingRegion region);

struct TrainingRegionOptions {
  TrainingRegion type = TrainingRegion::kTrajectories;
  // Solves in all, the first on the domain; each further one adds the states that the last
  // model's closed loop visited outside the region.
  int rounds = 2;
  // Closed-loop starts on the domain's boundary (BoundaryPoints: the corners first). 0: the
  // 2^n corners (64 above six states) and 16 per state.
  int starts = 0;
  // Collocation points added around the visited states, as a share of num_points.
  double point_share = 0.5;
  // Their spread around each visited state (normal, per state, relative to the region's width):
  // the HJB holds on a neighbourhood of each trajectory, since u* depends on the whole gradient.
  double jitter = 0.02;
  // A closed loop that leaves max_growth times the domain's half widths (around its centre) is
  // treated as diverged and adds nothing beyond that.
  double max_growth = 3;
  // With lqr_runs, the limited LQR controller's closed loop from the same starts adds the states
  // it visits outside the region too, where it comes home at a realised cost within lqr_run_gap
  // of the model's V(x0). It does not depend on V: where V beyond the region is too high, the
  // learned closed loop keeps away from there, and only another near-optimal controller's
  // trajectories show that the optimal ones go there. A run that costs far more than V took
  // another path (the clipped pendulum's LQR swings through several turns) and says nothing of
  // the optimal one. Off by default: it fixes detumbling's spline closed loop and breaks the tanh
  // pendulum's grown solve (README, "The training region").
  bool lqr_runs = false;
  double lqr_run_gap = 0.05;
  // Closed-loop runs simulated at once; the result does not depend on it.
  int num_threads = 2;

  bool IsValid(std::string* error) const;
};

// The states a model's closed loop visits outside the domain, and collocation points around them.
struct TrajectoryTube {
  int trajectories = 0;
  int diverged = 0;        // runs that left max_growth times the domain or blew up
  int unsettled = 0;       // runs that did neither but did not come home (x^T P x at the end
                           // above 1e-4 of its start, P the LQR value)
  // |J - V(x0)| / V(x0) over the runs, J the realised cost (plus x^T P x at the end): where the
  // learned V and its own closed loop disagree. A diverged or unsettled run counts as inf.
  double median_gap = 0;
  double max_gap = 0;
  int states_outside = 0;  // visited states (at the mesh nodes) outside the domain
  // Of those, the limited LQR controller's (TrainingRegionOptions::lqr_runs; only where points
  // are sampled, count > 0).
  int lqr_states_outside = 0;
  PointMatrix points;      // the new collocation points (jittered visited states)
  Eigen::VectorXd lower;   // bounding box of the domain and every visited state
  Eigen::VectorXd upper;
};

namespace internal {
// Starts for the tube: the domain's boundary.
int TubeStarts(const TrainingRegionOptions& options, int num_states);
// Draws count points around the visited states (with replacement), jittered (training_region.cc).
PointMatrix JitterAround(const std::vector<double>& states, int num_states, int count,
                         const Eigen::VectorXd& width, double jitter, uint64_t seed);
}  // namespace internal

// Simulates the model's closed loop from the domain's boundary over 10 time constants of the LQR
// closed loop (fixed-step RK4 on a geometric mesh) and samples count points around the states it
// visits outside [lower, upper]. Without an LQR solution (no time scale) nothing is sampled. The
// runs are split over options.num_threads and read in start order, so the result does not depend
// on it.
//
// The starts lie on the boundary of [lower, upper]; "outside" means outside [region_lower,
// region_upper] (the same box unless given: the training box, to check that it covers them).
// With count > 0 and options.lqr_runs the limited LQR's runs that come home, at a cost within
// options.lqr_run_gap of V(x0), add their states outside too; the gaps and the runs lost are the
// model's alone.
template <typename Problem>
TrajectoryTube SampleTrajectoryTube(const Problem& problem, const ValueModel& model,
                                    const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                                    const TrainingRegionOptions& options, int count,
                                    uint64_t seed, const Eigen::VectorXd* region_lower = nullptr,
                                    const Eigen::VectorXd* region_upper = nullptr,
                                    const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  TrajectoryTube tube;
  const Eigen::VectorXd box_lower = region_lower != nullptr ? *region_lower : lower;
  const Eigen::VectorXd box_upper = region_upper != nullptr ? *region_upper : upper;
  tube.lower = box_lower;
  tube.upper = box_upper;
  LqrResult solved;
  const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  if (!lqr.success) return tube;
  // By 10 time constants the slowest mode has decayed 2e4 times: the states are deep inside, and
  // a run that has not come home (x^T P x above 1e-4 of its start) is not on its way.
  const double horizon = 10.0 / lqr.slowest_rate;
  const std::vector<double> mesh = internal::GeometricMesh(horizon, 400, 10);
  const PointMatrix starts = BoundaryPoints(lower, upper, internal::TubeStarts(options, n), seed);
  const Policy<Problem> policy(problem, model);
  auto control = [&policy](const double* x, double* u) { policy.Evaluate(x, u); };
  // Divergence is judged against the starts' box, being outside against the region's.
  const Eigen::VectorXd centre = 0.5 * (lower + upper);
  const Eigen::VectorXd half = 0.5 * (upper - lower);
  const int count_starts = static_cast<int>(starts.rows());
  std::vector<Trajectory> runs(count_starts);
  std::string lqr_error;
  const Controller lqr_control = count > 0 && options.lqr_runs
                                     ? LqrController(problem, &lqr_error, &lqr)
                                     : Controller();
  std::vector<Trajectory> lqr_runs(lqr_control ? count_starts : 0);
  std::atomic<int> next{0};
  auto worker = [&]() {
    for (int s = next++; s < count_starts; s = next++) {
      runs[s] = SimulateOnMesh(problem, control, starts.row(s).data(), mesh, 2);
      if (lqr_control) {
        lqr_runs[s] = SimulateOnMesh(problem, lqr_control, starts.row(s).data(), mesh, 2);
      }
    }
  };
  const int threads = std::max(1, std::min(options.num_threads, count_starts));
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(worker);
  worker();
  for (std::thread& thread : pool) thread.join();

  std::vector<double> outside;
  std::vector<double> gaps;
  for (int s = 0; s < count_starts; ++s) {
    const Trajectory& run = runs[s];
    ++tube.trajectories;
    bool diverged = !run.completed;
    for (size_t k = 0; k < run.t.size(); ++k) {
      const Eigen::Map<const Eigen::Matrix<double, n, 1>> x(&run.x[k * n]);
      const Eigen::Matrix<double, n, 1> offset = (x - centre).cwiseAbs();
      if ((offset.array() > options.max_growth * half.array()).any()) {
        diverged = true;
        break;
      }
      if (((x - box_lower).array() < 0).any() || ((x - box_upper).array() > 0).any()) {
        outside.insert(outside.end(), x.data(), x.data() + n);
        tube.lower = tube.lower.cwiseMin(Eigen::VectorXd(x));
        tube.upper = tube.upper.cwiseMax(Eigen::VectorXd(x));
      }
    }
    tube.diverged += diverged;
    double gap = std::numeric_limits<double>::infinity();
    if (!diverged) {
      const Eigen::Map<const Eigen::Matrix<double, n, 1>> x0(starts.row(s).data());
      const Eigen::Map<const Eigen::Matrix<double, n, 1>> end(run.final_state(n));
      const double tail = end.dot(lqr.p * end);
      const bool unsettled = tail > 1e-4 * x0.dot(lqr.p * x0);
      tube.unsettled += unsettled;
      const double v0 = model.Value(starts.row(s).data());
      if (!unsettled && v0 > 0) gap = std::abs(run.cost.back() + tail - v0) / v0;
    }
    gaps.push_back(gap);
  }
  if (!gaps.empty()) {
    tube.max_gap = *std::max_element(gaps.begin(), gaps.end());
    tube.median_gap = internal::Median(gaps);
  }
  const size_t model_outside = outside.size();
  for (int s = 0; s < static_cast<int>(lqr_runs.size()); ++s) {
    const Trajectory& run = lqr_runs[s];
    if (!run.completed) continue;
    const Eigen::Map<const Eigen::Matrix<double, n, 1>> x0(starts.row(s).data());
    const Eigen::Map<const Eigen::Matrix<double, n, 1>> end(run.final_state(n));
    const double tail = end.dot(lqr.p * end);
    if (tail > 1e-4 * x0.dot(lqr.p * x0)) continue;
    const double v0 = model.Value(starts.row(s).data());
    if (!(run.cost.back() + tail <= (1 + options.lqr_run_gap) * v0)) continue;
    const size_t before = outside.size();
    bool diverged = false;
    for (size_t k = 0; k < run.t.size() && !diverged; ++k) {
      const Eigen::Map<const Eigen::Matrix<double, n, 1>> x(&run.x[k * n]);
      diverged = ((x - centre).cwiseAbs().array() > options.max_growth * half.array()).any();
      if (((x - box_lower).array() < 0).any() || ((x - box_upper).array() > 0).any()) {
        outside.insert(outside.end(), x.data(), x.data() + n);
      }
    }
    if (diverged) {
      outside.resize(before);
      continue;
    }
    for (size_t k = before; k < outside.size(); k += n) {
      const Eigen::Map<const Eigen::VectorXd> x(&outside[k], n);
      tube.lower = tube.lower.cwiseMin(x);
      tube.upper = tube.upper.cwiseMax(x);
    }
  }
  tube.lqr_states_outside = static_cast<int>((outside.size() - model_outside) / n);
  tube.states_outside = static_cast<int>(outside.size() / n);
  if (tube.states_outside > 0 && count > 0) {
    tube.points = internal::JitterAround(outside, n, count, tube.upper - tube.lower,
                                         options.jitter, seed);
    for (int i = 0; i < tube.points.rows(); ++i) {
      tube.lower = tube.lower.cwiseMin(Eigen::VectorXd(tube.points.row(i).transpose()));
      tube.upper = tube.upper.cwiseMax(Eigen::VectorXd(tube.points.row(i).transpose()));
    }
  }
  return tube;
}

}  // namespace xtfc

#endif  // XTFC_TRAINING_REGION_H_
