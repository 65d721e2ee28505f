// xtfc_detumbling: Problem 4 of the paper, spacecraft detumbling, x' = J^-1 (u - x cross J x).
//
//   xtfc_detumbling [--inertia=20,1.2,0.9,1.2,17,1.4,0.9,1.4,15 --q_diag=1,1,1 --r_diag=1,1,1]
//                   [--u_max=0.5] [solver flags]

#include "xtfc/cli.h"
#include "problems/paper_cli.h"

int main(int argc, char** argv) {
  return xtfc::cli::Main<xtfc::Detumbling>(
      argc, argv,
      xtfc::cli::PaperCli<xtfc::Detumbling>(
          "Learns the optimal detumbling controller of a rigid spacecraft (the paper's Problem 4) "
          "from the HJB equation with X-TFC and Ceres.\nUsage: xtfc_detumbling [flags]"));
}
