// xtfc_double_integrator: Problem 1 of the paper, x1' = x2, x2' = u, cost q x^T x + rho u^2.
//
//   xtfc_double_integrator [--state_weight=0.5] [--control_weight=0.5] [solver flags]

#include "xtfc/cli.h"
#include "problems/paper_cli.h"

int main(int argc, char** argv) {
  return xtfc::cli::Main<xtfc::DoubleIntegrator>(
      argc, argv,
      xtfc::cli::PaperCli<xtfc::DoubleIntegrator>(
          "Learns the optimal feedback controller of the double integrator (the paper's Problem 1) "
          "from the HJB equation with X-TFC and Ceres.\nUsage: xtfc_double_integrator [flags]"));
}
