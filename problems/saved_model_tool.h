// The common start of the tools that work on a saved model (xtfc_eval, xtfc_verify,
// xtfc_export): load --model, rebuild the problem it was trained on from its saved parameters,
// check the file's shapes and quadratic part against that problem, then hand both to the tool.
//
//   return RunOnSavedModel(FLAGS_model, [&](const auto& problem, const SavedModel& saved) {
//     using Problem = std::decay_t<decltype(problem)>;
//     ...
//     return kSuccess;
//   });

#ifndef XTFC_PROBLEMS_SAVED_MODEL_TOOL_H_
#define XTFC_PROBLEMS_SAVED_MODEL_TOOL_H_

#include <string>

#include "xtfc/cli.h"
#include "problems/paper_cli.h"
#include "problems/registry.h"

namespace xtfc::cli {

// The closed-loop flags (kClosedLoopFlags) simulate a saved model in xtfc_eval and the drivers;
// a tool that does not would ignore them: false with "--flag: ..." for the first one given.
inline bool RejectClosedLoopFlags(const std::string& tool, std::string* error) {
  const std::string flag = ClosedLoopFlagGiven();
  if (flag.empty()) return true;
  *error = "--" + flag + ": " + tool + " does not simulate the closed loop; xtfc_eval "
           "--model=M --x0=... or the model's driver does";
  return false;
}

// run(problem, saved) for the model file at path; its exit code, or kBadInput after one
// "error: --model: ..." line.
template <typename Run>
int RunOnSavedModel(const std::string& path, Run&& run) {
  if (path.empty()) return Fail("--model: required");
  SavedModel saved;
  std::string error;
  if (!RejectTrainingFlags(&error)) return Fail(error);
  if (!LoadModel(path, &saved, &error)) return Fail("--model: " + error);
  int code = kBadInput;
  const bool known = VisitProblem(saved.problem, [&](auto problem) {
    using Problem = decltype(problem);
    const ProblemCli<Problem> cli = PaperCli<Problem>();
    if (!ProblemFromSavedModel(path, saved, cli.tolerate, cli.build, &problem, &error)) {
      code = Fail(error);
    } else {
      code = run(static_cast<const Problem&>(problem), saved);
    }
  });
  if (!known) return Fail("--model: unknown problem '" + saved.problem + "'");
  return code;
}

}  // namespace xtfc::cli

#endif  // XTFC_PROBLEMS_SAVED_MODEL_TOOL_H_
