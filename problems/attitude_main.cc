// xtfc_attitude: rigid-body attitude (modified Rodrigues parameters) and rate together, six states
// and three torques; no closed form, so verify it with --verify_starts.
//
//   xtfc_attitude [--inertia=20,1.2,0.9,1.2,17,1.4,0.9,1.4,15 --q_diag=1,1,1,1,1,1 --r_diag=1,1,1]
//                 [--u_max=0.05] [solver flags]

#include "xtfc/cli.h"
#include "problems/paper_cli.h"

int main(int argc, char** argv) {
  return xtfc::cli::Main<xtfc::Attitude>(
      argc, argv,
      xtfc::cli::PaperCli<xtfc::Attitude>(
          "Learns the optimal attitude-and-rate controller of a rigid spacecraft (six states, "
          "three torques) from the HJB equation with X-TFC and Ceres.\nUsage: xtfc_attitude "
          "[flags]"));
}
