// Everything xtfc checks about a trained model, in one call: the errors against an exact solution
// and the HJB residual on held-out points, the stability of the closed loop at the origin, the
// closed loop from given starts (learned, limited LQR and, where known, exact policies), the
// largest sublevel set inside the domain, and the check against trajectory optimisation. The
// drivers report it (cli::Run), xtfc_bench takes its accuracy column from it and the tests
// assert on it, so all three judge a model the same way.
//
//   xtfc::AssessmentOptions options;             // validation and stability by default
//   options.closed_loop_starts = starts;         // optional: the closed loop from these
//   options.verify_starts = xtfc::SpreadPoints(lower, upper, 44, seed);   // optional
//   const xtfc::Assessment a = xtfc::Assess(problem, model, options);
//   a.validation.max_abs_residual, a.stability.stabilising, a.verification.summary, ...

#ifndef XTFC_ASSESSMENT_H_
#define XTFC_ASSESSMENT_H_

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "Eigen/Core"
#include "xtfc/sampling.h"
#include "xtfc/simulation.h"
#include "xtfc/validation.h"
#include "xtfc/value_model.h"
#include "xtfc/verification.h"

namespace xtfc {

struct AssessmentOptions {
  // Held-out points of the validation; empty: ValidationPoints(domain, seed), which no solve
  // trains on.
  PointMatrix validation_points;
  uint64_t seed = 1;
  // Closed-loop starts, one per row; none: no simulation.
  PointMatrix closed_loop_starts;
  SimulationOptions simulation;
  // The largest sublevel set {V <= c} inside the domain (SublevelSet).
  bool sublevel_set = true;
  // Starts checked against trajectory optimisation, one per row; none: no verification.
  PointMatrix verify_starts;
  VerificationOptions verification;
};

struct Assessment {
  PointMatrix validation_points;
  ValidationReport validation;
  // One row per validation point (ValidationColumn): V, V*, |V - V*|, residual.
  Eigen::MatrixXd validation_values;
  // rms r(x) on the validation points: the scale the HJB residual is judged against.
  double state_cost_rms = 0;
  StabilityReport stability;
  MonteCarloResult closed_loop;
  SublevelReport sublevel;
  VerificationReport verification;
};

// lqr, if given, is the problem's (a run's SolverSummary::lqr), which is otherwise solved here
// once for every check.
template <typename Problem>
Assessment Assess(const Problem& problem, const ValueModel& model,
                  const AssessmentOptions& options, const LqrResult* given_lqr = nullptr) {
  LqrResult solved;
  const LqrResult& lqr = internal::GivenOrSolvedLqr(problem, given_lqr, &solved);
  const Eigen::VectorXd lower = problem.domain.lower, upper = problem.domain.upper;
  Assessment a;
  a.validation_points = options.validation_points.rows() > 0
                            ? options.validation_points
                            : ValidationPoints(lower, upper, options.seed);
  a.validation = Validate(problem, model, a.validation_points, &a.validation_values);
  double sum = 0;
  for (int i = 0; i < a.validation_points.rows(); ++i) {
    const double r = problem.StateCost(a.validation_points.row(i).data());
    sum += r * r;
  }
  a.state_cost_rms =
      std::sqrt(sum / std::max<Eigen::Index>(1, a.validation_points.rows()));
  a.stability = CheckStability(problem, model, &lqr);
  a.closed_loop =
      RunMonteCarlo(problem, model, options.closed_loop_starts, options.simulation, &lqr);
  // Inside the domain: the training box of a trajectory region also holds corners no collocation
  // point reached, where V extrapolates.
  if (options.sublevel_set) {
    a.sublevel = SublevelSet(problem, model, lower, upper, a.validation_points);
  }
  if (options.verify_starts.rows() > 0) {
    a.verification = Verify(problem, model, options.verify_starts, options.verification, &lqr);
  }
  return a;
}

}  // namespace xtfc

#endif  // XTFC_ASSESSMENT_H_
