// xtfc_double_integrator: Problem 1 of the paper, x1' = x2, x2' = u, cost q x^T x + rho u^2.
//
//   xtfc_double_integrator [--state_weight=0.5] [--control_weight=0.5] [solver flags]

#include "problems/driver.h"
#include "problems/problem_flags.h"

int main(int argc, char** argv) {
  xtfc::driver::Init(
      "Learns the optimal feedback controller of the double integrator (the paper's Problem 1) "
      "from the HJB equation with X-TFC and Ceres.\nUsage: xtfc_double_integrator [flags]",
      &argc, &argv);
  xtfc::DoubleIntegrator problem;
  std::string error;
  if (!xtfc::driver::BuildProblem(&problem, &error)) return xtfc::driver::Fail(error);
  return xtfc::driver::Run("double_integrator", problem);
}
