// xtfc_pendulum: Problem 3 of the paper, the torque-limited inverted pendulum.
//
//   xtfc_pendulum [--mass=1 --length=0.5 --inertia_com=0.0833 --gravity=9.81]
//                 [--q_diag=1,1 --control_weight=1 --u_max=8] [solver flags]

#include "xtfc/cli.h"
#include "problems/paper_cli.h"

int main(int argc, char** argv) {
  return xtfc::cli::Main<xtfc::Pendulum>(
      argc, argv,
      xtfc::cli::PaperCli<xtfc::Pendulum>(
          "Learns the optimal feedback controller of the torque-limited inverted pendulum (the "
          "paper's Problem 3) from the HJB equation with X-TFC and Ceres.\n"
          "Usage: xtfc_pendulum [flags]"));
}
