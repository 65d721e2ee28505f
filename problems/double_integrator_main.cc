// xtfc_double_integrator: Problem 1 of the paper, x1' = x2, x2' = u, cost q x^T x + rho u^2.
//
//   xtfc_double_integrator [--state_weight=0.5] [--control_weight=0.5] [solver flags]
//   xtfc_double_integrator --helpon=driver   # the solver flags

#include <cmath>

#include "gflags/gflags.h"
#include "problems/double_integrator.h"
#include "problems/driver.h"

DEFINE_double(state_weight, 0.5, "q in r(x) = q x^T x (the paper: 1/2).");

int main(int argc, char** argv) {
  xtfc::driver::Init(
      "Learns the optimal feedback controller of the double integrator (the paper's Problem 1) "
      "from the HJB equation with X-TFC and Ceres.\nUsage: xtfc_double_integrator [flags]",
      &argc, &argv);
  xtfc::DoubleIntegrator problem;
  if (!(std::isfinite(FLAGS_state_weight) && FLAGS_state_weight > 0)) {
    return xtfc::driver::Fail("--state_weight: must be positive");
  }
  problem.state_weight = FLAGS_state_weight;
  std::string error;
  if (!xtfc::driver::ApplyProblemFlags(&problem, &error)) return xtfc::driver::Fail(error);
  return xtfc::driver::Run("double_integrator", problem);
}
