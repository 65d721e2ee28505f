// Closed-loop simulation of a feedback policy, and Monte Carlo statistics over many starts.
//
// Integrates x' = A(x) + B(x) pi(x) together with the accumulated running cost
// J(t) = int_0^t r(x) + g(pi(x)) ds as an extra state, with Boost.Odeint's adaptive Dormand-Prince
// 5(4) stepper (dense output, so samples every output_step cost no accuracy). For the optimal
// policy J(infinity) = V(x0): the Monte Carlo report compares the two.
//
//   xtfc::SimulationOptions sim;
//   sim.horizon = 10;
//   xtfc::Trajectory traj = xtfc::Simulate(problem, xtfc::LearnedController(policy), x0, sim);
//   xtfc::MonteCarloResult mc = xtfc::RunMonteCarlo(problem, model, starts, sim);

#ifndef XTFC_SIMULATION_H_
#define XTFC_SIMULATION_H_

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "xtfc/lqr.h"
#include "xtfc/policy.h"
#include "xtfc/problem.h"
#include "xtfc/sampling.h"

namespace xtfc {

struct SimulationOptions {
  // Simulated time [s] and the sampling step of the recorded trajectory.
  double horizon = 10.0;
  double output_step = 0.01;
  // Dormand-Prince error tolerances (absolute and relative, per state). Much tighter than 1e-7
  // makes the step size collapse on learned policies: their u(x) carries rounding noise from the
  // large cancelling beta of a near-exact fit, which the error estimator takes for roughness.
  double abs_tolerance = 1e-6;
  double rel_tolerance = 1e-6;
  // A trajectory has converged when |x(horizon)| <= convergence_tolerance.
  double convergence_tolerance = 1e-3;
  // Adaptive steps per trajectory before the run is abandoned (Trajectory::completed false): a
  // policy that chatters across a kink makes the step size collapse, and the run would never
  // end.
  int max_steps = 200000;

  bool IsValid(std::string* error) const;
};

// One simulated trajectory, sampled every output_step: rows of t, x (n), u (m) and J.
struct Trajectory {
  std::vector<double> t;
  std::vector<double> x;     // size t.size() * n
  std::vector<double> u;     // size t.size() * m
  std::vector<double> cost;  // accumulated running cost
  bool finite = true;        // false if the state blew up (the run stops there)
  bool completed = true;     // false if the run stopped early (blew up, or hit max_steps)

  const double* final_state(int n) const { return x.data() + x.size() - n; }
};

// A controller maps x (n values) to u (m values).
using Controller = std::function<void(const double* x, double* u)>;

namespace internal {
// The rate of the state (n values) and of the running cost r(x) + g(u) (value n) under the
// closed loop x' = A(x) + B(x) c(x): what both simulators integrate.
template <typename Problem, typename Control>
void ClosedLoopWithCost(const Problem& problem, const ControlLaw<Problem::kNumControls>& law,
                        const Control& controller, const double* s, double* dsdt) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  double u[m];
  double a[n];
  double b[n * m];
  controller(s, u);
  problem.Drift(s, a);
  problem.InputMatrix(s, b);
  for (int i = 0; i < n; ++i) {
    dsdt[i] = a[i];
    for (int k = 0; k < m; ++k) dsdt[i] += b[i * m + k] * u[k];
  }
  dsdt[n] = problem.StateCost(s) + law.Cost(u);
}

// The integrators proper, compiled once in the library (Boost.Odeint stays out of the headers):
// rate(s, dsdt) is the closed loop with its running cost as the extra state n, controller(x, u)
// gives the u recorded beside each sample.
using ClosedLoopRate = std::function<void(const double* s, double* dsdt)>;
Trajectory IntegrateAdaptive(int n, int m, const ClosedLoopRate& rate, const Controller& controller,
                             const double* x0, const SimulationOptions& options);
Trajectory IntegrateOnMesh(int n, int m, const ClosedLoopRate& rate, const Controller& controller,
                           const double* x0, const std::vector<double>& t, int substeps,
                           double bound);

// u = -K x, limited like the problem's controls (LqrController); a type of its own where a
// closed loop is templated on its controller.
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
}  // namespace internal

template <typename Problem>
Trajectory Simulate(const Problem& problem, const Controller& controller, const double* x0,
                    const SimulationOptions& options) {
  const ControlLaw<Problem::kNumControls> law = MakeControlLaw(problem);
  return internal::IntegrateAdaptive(
      Problem::kNumStates, Problem::kNumControls,
      [&](const double* s, double* dsdt) {
        internal::ClosedLoopWithCost(problem, law, controller, s, dsdt);
      },
      controller, x0, options);
}

// The closed loop x' = A(x) + B(x) c(x) and its running cost by fixed-step RK4 (Boost.Odeint's
// runge_kutta4) over the node times t, each interval cut into `substeps` equal steps; the
// trajectory holds the nodes. Deterministic and bounded (no step-size control to collapse on a
// kinked or chattering policy). The run stops early (completed false) when the state is not
// finite or leaves |x|_inf <= bound.
template <typename Problem, typename Control>
Trajectory SimulateOnMesh(const Problem& problem, const Control& controller, const double* x0,
                          const std::vector<double>& t, int substeps,
                          double bound = std::numeric_limits<double>::infinity()) {
  const ControlLaw<Problem::kNumControls> law = MakeControlLaw(problem);
  return internal::IntegrateOnMesh(
      Problem::kNumStates, Problem::kNumControls,
      [&](const double* s, double* dsdt) {
        internal::ClosedLoopWithCost(problem, law, controller, s, dsdt);
      },
      [&](const double* x, double* u) { controller(x, u); }, x0, t, substeps, bound);
}

// The learned policy as a Controller.
template <typename Problem>
Controller LearnedController(const Policy<Problem>& policy) {
  // One pass over the neurons (Evaluate), the same u as Control() to rounding.
  return [policy](const double* x, double* u) { policy.Evaluate(x, u); };
}

// u = -K x of the linearisation's LQR, limited like the problem's controls: clipped to the box
// for kClip, saturated smoothly (ubar tanh(u / ubar)) for kTanh, whose cost is infinite on the
// bound. Returns an empty Controller if the LQR problem has no stabilising solution. lqr, if
// given, is the problem's (SolveLqr(problem)), which is otherwise solved here.
template <typename Problem>
Controller LqrController(const Problem& problem, std::string* error,
                         const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  LqrResult solved;
  const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  if (!lqr.success) {
    *error = lqr.message;
    return Controller();
  }
  return internal::LimitedLqr<n, m>{lqr.k, GetControlLimits(problem)};
}

// The exact optimal policy, where the problem knows it (empty Controller otherwise).
template <typename Problem>
Controller ExactController(const Problem& problem) {
  double probe[Problem::kNumStates] = {};
  double u[Problem::kNumControls];
  if (!ExactControl(problem, probe, u)) return Controller();
  return [problem](const double* x, double* out) { ExactControl(problem, x, out); };
}

struct ClosedLoopReport {
  int trajectories = 0;
  // Of the learned policy.
  double converged_fraction = 0;
  double max_control_violation = 0;  // max over samples of the distance of u to the box
  // Median of |J(x0) - V(x0)| / V(x0), J the realised cost plus x(T)^T P x(T) (P the LQR value).
  double median_cost_gap = 0;
  double max_final_state_norm = 0;
  // Of the LQR comparison (NaN where LQR is not available).
  double lqr_converged_fraction = std::numeric_limits<double>::quiet_NaN();
  double mean_cost_ratio_vs_lqr = std::numeric_limits<double>::quiet_NaN();  // mean J / J_lqr
  // Starts where the learned closed loop did not converge, or costs more than the LQR one by
  // over WorseThanLqrMargin (0 where LQR is not available).
  int worse_than_lqr = 0;
  // max over starts where both loops came home of (J - J_lqr) / J_lqr (NaN where none did).
  double max_excess_over_lqr = std::numeric_limits<double>::quiet_NaN();
  // Runs of either policy that stayed finite but ended at SimulationOptions::max_steps, before
  // the horizon; each is judged where it stopped.
  int step_capped = 0;
};

// Ten times what the integration's tolerances let a run's cost be off by: a smaller excess of the
// learned loop's cost over the LQR one's could be the integrator's, a larger one is the policy's.
inline double WorseThanLqrMargin(const SimulationOptions& options, double lqr_cost) {
  return 10 * (options.abs_tolerance + options.rel_tolerance * std::abs(lqr_cost));
}

struct MonteCarloResult {
  ClosedLoopReport report;
  std::vector<Trajectory> learned;
  std::vector<Trajectory> lqr;    // empty where LQR is not available
  std::vector<Trajectory> exact;  // empty where the exact policy is unknown
};

namespace internal {
double Norm(const double* x, int n);
double Median(std::vector<double> values);
}  // namespace internal

// Simulates every row of starts under the learned, LQR and (where known) exact policies. lqr, if
// given, is the problem's (SolveLqr(problem)), which is otherwise solved here.
template <typename Problem>
MonteCarloResult RunMonteCarlo(const Problem& problem, const ValueModel& model,
                               const PointMatrix& starts, const SimulationOptions& options,
                               const LqrResult* given_lqr = nullptr) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const Policy<Problem> policy(problem, model);
  const Controller learned = LearnedController(policy);
  LqrResult solved;
  const LqrResult& lqr_result = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  std::string lqr_error;
  const Controller lqr = LqrController(problem, &lqr_error, &lqr_result);
  // The realised cost plus the LQR value of what is left at the horizon (or where the step cap
  // ended the run): a run that has not come home by then (slow modes, a short --horizon) would
  // otherwise read as cheaper than V.
  auto realised = [&lqr_result](const Trajectory& run) {
    double cost = run.cost.back();
    if (lqr_result.success && run.finite) {
      const Eigen::Map<const Eigen::Matrix<double, n, 1>> end(run.final_state(n));
      cost += end.dot(lqr_result.p * end);
    }
    return cost;
  };
  const Controller exact = ExactController(problem);
  const ControlLimits<m> limits = GetControlLimits(problem);

  MonteCarloResult result;
  ClosedLoopReport& report = result.report;
  report.trajectories = static_cast<int>(starts.rows());
  std::vector<double> gaps;
  double ratio_sum = 0;
  int converged = 0, lqr_converged = 0;
  for (int s = 0; s < starts.rows(); ++s) {
    const double* x0 = starts.row(s).data();
    result.learned.push_back(Simulate(problem, learned, x0, options));
    const Trajectory& traj = result.learned.back();
    report.step_capped += traj.finite && !traj.completed;
    // Where the run ended: the horizon, or the step cap (the last sample is where it stopped).
    const double final_norm = traj.finite ? internal::Norm(traj.final_state(n), n)
                                          : std::numeric_limits<double>::infinity();
    report.max_final_state_norm = std::max(report.max_final_state_norm, final_norm);
    converged += final_norm <= options.convergence_tolerance;
    if (limits.type != ControlLimitType::kNone) {
      for (size_t i = 0; i < traj.u.size(); ++i) {
        const int c = static_cast<int>(i % m);
        report.max_control_violation =
            std::max({report.max_control_violation, traj.u[i] - limits.upper[c],
                      limits.lower[c] - traj.u[i]});
      }
    }
    const double v0 = model.Value(x0);
    const double cost = realised(traj);
    if (v0 > 0) gaps.push_back(std::abs(cost - v0) / v0);
    // A V that is not a number contradicts any cost.
    if (std::isnan(v0)) gaps.push_back(std::numeric_limits<double>::infinity());
    if (lqr) {
      result.lqr.push_back(Simulate(problem, lqr, x0, options));
      const Trajectory& ref = result.lqr.back();
      report.step_capped += ref.finite && !ref.completed;
      const bool lqr_home = ref.finite && internal::Norm(ref.final_state(n), n) <=
                                              options.convergence_tolerance;
      lqr_converged += lqr_home;
      const double lqr_cost = realised(ref);
      ratio_sum += cost / lqr_cost;
      // Against an LQR run that did not converge either, the costs say nothing.
      const bool home = final_norm <= options.convergence_tolerance;
      report.worse_than_lqr +=
          lqr_home && (!home || cost > lqr_cost + WorseThanLqrMargin(options, lqr_cost));
      if (lqr_home && home && lqr_cost > 0) {
        const double excess = (cost - lqr_cost) / lqr_cost;
        if (!(excess <= report.max_excess_over_lqr)) report.max_excess_over_lqr = excess;
      }
    }
    if (exact) result.exact.push_back(Simulate(problem, exact, x0, options));
  }
  if (report.trajectories > 0) {
    report.converged_fraction = static_cast<double>(converged) / report.trajectories;
    report.median_cost_gap = internal::Median(gaps);
    if (lqr) {
      report.lqr_converged_fraction = static_cast<double>(lqr_converged) / report.trajectories;
      report.mean_cost_ratio_vs_lqr = ratio_sum / report.trajectories;
    }
  }
  return result;
}

}  // namespace xtfc

#endif  // XTFC_SIMULATION_H_
