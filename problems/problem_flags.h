// Building each of the paper's problems from its command-line flags.
//
// Each Build function applies the problem's own flags (defined in problems/<name>_flags.cc) and
// then the flags every problem shares (domain, control weight, limits; driver.h), and validates
// the result. The drivers call them on the user's command line; xtfc_eval calls them after
// restoring the flags saved with a model, so a saved model's problem is rebuilt by the same code.

#ifndef XTFC_PROBLEMS_PROBLEM_FLAGS_H_
#define XTFC_PROBLEMS_PROBLEM_FLAGS_H_

#include <string>
#include <vector>

#include "problems/attitude.h"
#include "problems/detumbling.h"
#include "problems/double_integrator.h"
#include "problems/exact_family.h"
#include "problems/nonlinear.h"
#include "problems/pendulum.h"
#include "problems/registry.h"
#include "xtfc/cli.h"

namespace xtfc::cli {

// Sets the flag defaults a problem's driver uses where the library's do not suit it (before the
// command line is parsed); xtfc_bench calls it too, so its "(defaults)" are the driver's.
void SetDriverDefaults(const std::string& problem);

// Every paper problem's own flags, each once: what a model saved before parameters were per
// problem may list at their defaults.
std::vector<std::string> AllOwnParameters();
// A problem's own flags (Run saves them with the model, after the shared ones).
const std::vector<std::string>& OwnParameters(const std::string& problem);

// Each fails on a parameter of another problem set away from its default.
bool BuildProblem(DoubleIntegrator* problem, std::string* error);
bool BuildProblem(Nonlinear* problem, std::string* error);
bool BuildProblem(Pendulum* problem, std::string* error);
bool BuildProblem(Detumbling* problem, std::string* error);
bool BuildProblem(Attitude* problem, std::string* error);
bool BuildProblem(ExactFamily6* problem, std::string* error);

// How cli::Main meets a paper problem: its registry name, its own flags and defaults, and
// BuildProblem. Another problem's parameter in an older model file is tolerated at its default.
template <typename Problem>
ProblemCli<Problem> PaperCli(const std::string& usage = "") {
  ProblemCli<Problem> cli;
  cli.name = ProblemName<Problem>();
  cli.usage = usage + "\nWith a saved model of this problem: --model=M --points=P [--out=O] to "
                      "evaluate it, --model=M --verify_starts=N to verify it.";
  cli.own_parameters = OwnParameters(cli.name);
  cli.tolerated = AllOwnParameters();
  const std::string name = cli.name;
  cli.set_defaults = [name] { SetDriverDefaults(name); };
  cli.build = [](Problem* problem, std::string* error) { return BuildProblem(problem, error); };
  return cli;
}

}  // namespace xtfc::cli

#endif  // XTFC_PROBLEMS_PROBLEM_FLAGS_H_
