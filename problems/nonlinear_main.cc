// xtfc_nonlinear: Problem 2 of the paper, a nonlinear benchmark with V* = 1/2 x1^2 + x2^2.
//
//   xtfc_nonlinear [solver flags]
//   xtfc_nonlinear --u_max=0.5     # the paper's constrained case (clipped control)

#include "xtfc/cli.h"
#include "problems/paper_cli.h"

int main(int argc, char** argv) {
  return xtfc::cli::Main<xtfc::Nonlinear>(
      argc, argv,
      xtfc::cli::PaperCli<xtfc::Nonlinear>(
          "Learns the optimal feedback controller of the paper's nonlinear benchmark (Problem 2) "
          "from the HJB equation with X-TFC and Ceres.\nUsage: xtfc_nonlinear [flags]"));
}
