// xtfc_chain's parts: the driver of a chain of a given length (its parameters are Chain's own).
// The length is a template parameter (a problem's dimension is a compile-time constant), so
// chain_main.cc reads
// --oscillators, or a saved model's, and calls the instantiation that matches; each length is
// compiled in its own translation unit (chain_instance.cc).

#ifndef XTFC_PROBLEMS_CHAIN_DRIVER_H_
#define XTFC_PROBLEMS_CHAIN_DRIVER_H_

#include <string>

#include "problems/chain.h"
#include "xtfc/cli.h"

namespace xtfc::cli {

// The chain lengths xtfc_chain is built for.
constexpr int kMinOscillators = 2;
constexpr int kMaxOscillators = 5;

template <int K>
int ChainMain(int argc, char** argv);

#ifdef XTFC_CHAIN_DEFINE_MAIN
template <int K>
int ChainMain(int argc, char** argv) {
  ProblemCli<Chain<K>> cli;
  cli.usage =
      "Learns the optimal feedback controller of a chain of K coupled nonlinear oscillators "
      "(2K states, one force at the free end; the exact value is the chain's energy) with "
      "X-TFC and Ceres.\nUsage: xtfc_chain --oscillators=K [--hardening=1 --stiffness=1 "
      "--dissipation=0.5] [flags] | --model=M --points=P [--out=O] | --model=M "
      "--verify_starts=N | --model=M --export_c --output_dir=D";
  return Main<Chain<K>>(argc, argv, cli);
}
#endif  // XTFC_CHAIN_DEFINE_MAIN

}  // namespace xtfc::cli

#endif  // XTFC_PROBLEMS_CHAIN_DRIVER_H_
