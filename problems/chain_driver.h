// xtfc_chain's parts: its flags and the driver of a chain of a given length. The length is a
// template parameter (a problem's dimension is a compile-time constant), so chain_main.cc reads
// --oscillators, or a saved model's, and calls the instantiation that matches; each length is
// compiled in its own translation unit (chain_instance.cc).

#ifndef XTFC_PROBLEMS_CHAIN_DRIVER_H_
#define XTFC_PROBLEMS_CHAIN_DRIVER_H_

#include <cmath>
#include <string>

#include "gflags/gflags.h"
#include "problems/chain.h"
#include "xtfc/cli.h"

DECLARE_int32(oscillators);
DECLARE_double(stiffness);
DECLARE_double(hardening);
DECLARE_double(dissipation);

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
      "--verify_starts=N";
  cli.own_parameters = {"oscillators", "stiffness", "hardening", "dissipation"};
  cli.build = [](Chain<K>* chain, std::string* error) {
    // The instantiation was chosen from the command line or the model; a flag file that sets
    // another length reaches here.
    if (FLAGS_oscillators != K) {
      *error = "--oscillators: " + std::to_string(FLAGS_oscillators) +
               " given to the driver of " + std::to_string(K) +
               " (give --oscillators on the command line)";
      return false;
    }
    const auto positive = [error](const char* name, double value, bool zero_allowed) {
      if (std::isfinite(value) && (value > 0 || (zero_allowed && value == 0))) return true;
      *error = std::string("--") + name + ": must be " +
               (zero_allowed ? "non-negative" : "positive") + " and finite, got " +
               std::to_string(value);
      return false;
    };
    if (!positive("stiffness", FLAGS_stiffness, false) ||
        !positive("hardening", FLAGS_hardening, true) ||
        !positive("dissipation", FLAGS_dissipation, false)) {
      return false;
    }
    chain->stiffness = FLAGS_stiffness;
    chain->hardening = FLAGS_hardening;
    chain->dissipation = FLAGS_dissipation;
    return ApplyProblemFlags(chain, error);
  };
  return Main<Chain<K>>(argc, argv, cli);
}
#endif  // XTFC_CHAIN_DEFINE_MAIN

}  // namespace xtfc::cli

#endif  // XTFC_PROBLEMS_CHAIN_DRIVER_H_
