// The common start of the tools that work on a saved model (xtfc_eval, xtfc_verify,
// xtfc_export): load --model, rebuild the problem it was trained on from its saved parameters,
// check the file's shapes against that problem, then hand both to the tool.
//
//   return RunOnSavedModel(FLAGS_model, [&](const auto& problem, const SavedModel& saved) {
//     using Problem = std::decay_t<decltype(problem)>;
//     ...
//     return kSuccess;
//   });

#ifndef XTFC_PROBLEMS_SAVED_MODEL_TOOL_H_
#define XTFC_PROBLEMS_SAVED_MODEL_TOOL_H_

#include <string>

#include "problems/driver.h"
#include "problems/problem_flags.h"
#include "problems/registry.h"

namespace xtfc::driver {

// run(problem, saved) for the model file at path; its exit code, or kBadInput after one
// "error: --model: ..." line.
template <typename Run>
int RunOnSavedModel(const std::string& path, Run&& run) {
  if (path.empty()) return Fail("--model: required");
  SavedModel saved;
  std::string error;
  if (!LoadModel(path, &saved, &error)) return Fail("--model: " + error);
  int code = kBadInput;
  const bool known = VisitProblem(saved.problem, [&](auto problem) {
    if (!RestoreProblemFlags(saved, &error)) {
      code = Fail(error);
      return;
    }
    constexpr int n = decltype(problem)::kNumStates;
    constexpr int m = decltype(problem)::kNumControls;
    if (!BuildProblem(&problem, &error)) {
      code = Fail("--model: its problem parameters: " + error);
    } else if (saved.model.num_states() != n || saved.num_controls != m) {
      code = Fail("--model: " + saved.problem + " has " + std::to_string(n) + " states and " +
                  std::to_string(m) + " controls, the file " +
                  std::to_string(saved.model.num_states()) + " and " +
                  std::to_string(saved.num_controls));
    } else {
      code = run(static_cast<const decltype(problem)&>(problem), saved);
    }
  });
  if (!known) return Fail("--model: unknown problem '" + saved.problem + "'");
  return code;
}

}  // namespace xtfc::driver

#endif  // XTFC_PROBLEMS_SAVED_MODEL_TOOL_H_
