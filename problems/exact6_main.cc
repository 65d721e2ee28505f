// xtfc_exact6: a six-state, two-control problem with an exact non-quadratic value function
// (problems/exact_family.h), to measure xtfc's accuracy and cost above three states.
//
//   xtfc_exact6 [--quartic=1] [--input_variation=0] [--family_seed=1] [solver flags]

#include "xtfc/cli.h"
#include "problems/paper_cli.h"

int main(int argc, char** argv) {
  return xtfc::cli::Main<xtfc::ExactFamily6>(
      argc, argv,
      xtfc::cli::PaperCli<xtfc::ExactFamily6>(
          "Learns the value function of a six-state problem whose exact value is known "
          "(V* = y + k y^2 / 4, y = x^T P0 x), with X-TFC and Ceres.\nUsage: xtfc_exact6 "
          "[flags]"));
}
