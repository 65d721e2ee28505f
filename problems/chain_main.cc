// xtfc_chain: a chain of K coupled nonlinear oscillators (problems/chain.h), 2K states, with an
// exact value function, to measure what each added state costs.
//
//   xtfc_chain [--oscillators=3] [--hardening=1] [--stiffness=1] [--dissipation=0.5] [flags]
//
// Written against the installed headers only, as a user's problem would be; the length picks
// the compiled instantiation.

#include <cerrno>
#include <cstdlib>
#include <string>

#include "problems/chain_driver.h"
#include "xtfc/model_io.h"

namespace {

// Without --oscillators (or a saved model's).
constexpr int kDefaultOscillators = 3;

bool ParseLength(const std::string& text, int* k) {
  if (text.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long value = std::strtol(text.c_str(), &end, 10);
  if (errno != 0 || *end != '\0' || value < xtfc::cli::kMinOscillators ||
      value > xtfc::cli::kMaxOscillators) {
    return false;
  }
  *k = static_cast<int>(value);
  return true;
}

template <int K>
int Dispatch(int k, int argc, char** argv) {
  if constexpr (K > xtfc::cli::kMaxOscillators) {
    return xtfc::cli::Fail("--oscillators: no driver for " + std::to_string(k));
  } else {
    return k == K ? xtfc::cli::ChainMain<K>(argc, argv) : Dispatch<K + 1>(k, argc, argv);
  }
}

}  // namespace

int main(int argc, char** argv) {
  const std::string range = std::to_string(xtfc::cli::kMinOscillators) + " to " +
                            std::to_string(xtfc::cli::kMaxOscillators);
  int k = kDefaultOscillators;
  const std::string given = xtfc::cli::FlagOnCommandLine(argc, argv, "oscillators");
  if (!given.empty() && !ParseLength(given, &k)) {
    return xtfc::cli::Fail("--oscillators: must be an integer from " + range + ", got '" + given +
                           "'");
  }
  // A saved model fixes the length; an unreadable file is left to the driver to report.
  const std::string model = xtfc::cli::FlagOnCommandLine(argc, argv, "model");
  xtfc::SavedModel saved;
  std::string error;
  if (!model.empty() && xtfc::LoadModel(model, &saved, &error) && saved.problem == "chain") {
    const auto found = saved.problem_parameters.find("oscillators");
    if (found == saved.problem_parameters.end() || !ParseLength(found->second, &k)) {
      return xtfc::cli::Fail("--model: its problem parameters: oscillators must be an integer "
                             "from " + range);
    }
  }
  return Dispatch<xtfc::cli::kMinOscillators>(k, argc, argv);
}
