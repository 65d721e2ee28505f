// How cli::Main meets each of the paper's problems (and the attitude and exact6 problems): the
// name the registry gives it, its usage text, and the tolerance older model files need. Each
// problem's parameters and driver defaults are its own (DeclareParameters, DriverDefaults, in its
// header); nothing here is per problem.

#ifndef XTFC_PROBLEMS_PAPER_CLI_H_
#define XTFC_PROBLEMS_PAPER_CLI_H_

#include <string>

#include "problems/registry.h"
#include "xtfc/cli.h"

namespace xtfc::cli {

// True when name is a parameter some registered problem declares and value is "" or that
// problem's default: what models saved when every problem's parameters were recorded carry.
bool IsRegisteredProblemDefault(const std::string& name, const std::string& value);

// For a tool that meets the problem as a name (xtfc_bench): registers the parameter flags of the
// registered problem called name and applies its driver defaults, before Init. False when no
// problem has that name (nothing is registered).
bool PrepareProblemFlags(const std::string& name);

template <typename Problem>
ProblemCli<Problem> PaperCli(const std::string& usage = "") {
  ProblemCli<Problem> cli;
  cli.name = ProblemName<Problem>();
  cli.usage = usage + "\nWith a saved model of this problem: --model=M --points=P [--out=O] to "
                      "evaluate it, --model=M --verify_starts=N to verify it, --model=M "
                      "--export_c --output_dir=D to write it as C99.";
  cli.tolerate = IsRegisteredProblemDefault;
  return cli;
}

}  // namespace xtfc::cli

#endif  // XTFC_PROBLEMS_PAPER_CLI_H_
