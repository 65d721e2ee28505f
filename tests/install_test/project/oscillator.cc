// A user's own problem (oscillator.h), solved and verified through xtfc's installed public API.
#include <cmath>
#include <iostream>

#include "oscillator.h"
#include "xtfc/xtfc.h"

int main() {
  const Oscillator problem;
  xtfc::SolverOptions options;  // LQR warm start, then Levenberg-Marquardt
  xtfc::ValueModel model;
  xtfc::SolverSummary summary;
  if (!xtfc::Solve(problem, options, &model, &summary)) {
    std::cerr << "solve failed: " << summary.message << "\n";
    return 1;
  }
  std::cout << summary.BriefReport() << "\n";

  // Held-out check: the 101 x 101 grid, never used for training.
  const xtfc::PointMatrix grid =
      xtfc::ValidationPoints(problem.domain.lower, problem.domain.upper, /*seed=*/1);
  const xtfc::ValidationReport report = xtfc::Validate(problem, model, grid);
  const xtfc::StabilityReport stability = xtfc::CheckStability(problem, model);
  std::cout << "max |V - V*| = " << report.max_abs_value_error
            << ", max |u - u*| = " << report.max_abs_control_error
            << ", stabilising: " << (stability.stabilising ? "yes" : "no") << "\n";

  // Use the controller.
  const xtfc::Policy<Oscillator> policy(problem, model);
  const double x[2] = {0.5, -0.25};
  double u[1];
  policy.Control(x, u);
  std::cout << "u(0.5, -0.25) = " << u[0] << " (exact " << -x[1] * (1 + x[0] * x[0]) << ")\n";

  // Where no closed form exists this is the check that counts: V and the closed loop against
  // trajectory optimisation from starts over the whole domain, its corners first.
  const xtfc::PointMatrix starts =
      xtfc::SpreadPoints(problem.domain.lower, problem.domain.upper, 8, /*seed=*/3);
  const xtfc::VerificationReport verified =
      xtfc::Verify(problem, model, starts, xtfc::VerificationOptions());
  std::cout << "verified " << verified.summary.verified << " starts: max |V - J_opt| / J_opt = "
            << verified.summary.max_value_error << ", the closed loop "
            << verified.summary.max_learned_gap << " above J_opt at worst\n";

  const bool ok = report.max_abs_value_error <= 1e-6 && report.max_abs_control_error <= 1e-5 &&
                  stability.stabilising && verified.summary.verified == 8 &&
                  verified.summary.max_value_error <= 1e-6 &&
                  verified.summary.learned_worse_than_lqr == 0;
  return ok ? 0 : 1;
}
