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

#include "problems/detumbling.h"
#include "problems/double_integrator.h"
#include "problems/nonlinear.h"
#include "problems/pendulum.h"

namespace xtfc::driver {

// Sets the flag defaults a problem's driver uses where the library's do not suit it (before the
// command line is parsed); xtfc_bench calls it too, so its "(defaults)" are the driver's.
void SetDriverDefaults(const std::string& problem);

// The parameters that define a problem's instance: its own flags and the shared ones (domain,
// control weight, limits). A saved model records these and nothing else.
std::vector<std::string> ProblemParameters(const std::string& problem);
// True for a parameter of some other problem only (a saved model of an older format lists them
// all, at their defaults).
bool IsOtherProblemsParameter(const std::string& problem, const std::string& name);

// Each fails on a parameter of another problem set away from its default.
bool BuildProblem(DoubleIntegrator* problem, std::string* error);
bool BuildProblem(Nonlinear* problem, std::string* error);
bool BuildProblem(Pendulum* problem, std::string* error);
bool BuildProblem(Detumbling* problem, std::string* error);

}  // namespace xtfc::driver

#endif  // XTFC_PROBLEMS_PROBLEM_FLAGS_H_
