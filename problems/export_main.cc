// xtfc_export: a saved model as one dependency-free C99 source and header pair.
//
//   xtfc_export --model=model.json --output_dir=DIR [--prefix=xtfc] [--input_matrix=auto]
//
// writes DIR/<prefix>.h and DIR/<prefix>.c (c_export.h): <prefix>_policy (double) and
// <prefix>_policyf (float), u(x) and V(x) in one pass, non-zero outside the training box. Where
// the problem's B(x) is not constant the user supplies <prefix>_input_matrix[f]. Both files are
// published together or not at all. Exit codes: 0 written, 1 bad input.

#include <iostream>
#include <string>

#include "gflags/gflags.h"
#include "xtfc/cli.h"
#include "problems/saved_model_tool.h"
#include "xtfc/c_export.h"

DECLARE_string(model);
DECLARE_string(output_dir);

namespace xtfc::cli {
namespace {

int ToolMain() {
  if (FLAGS_model.empty()) return Fail("--model: required");
  // The options are checked before the model is read: a bad --prefix wastes no load.
  CExportOptions options;
  std::string error;
  if (!ExportOptionsFromFlags(&options, &error) ||
      !RejectClosedLoopFlags("xtfc_export", &error)) {
    return Fail(error);
  }
  return RunOnSavedModel(FLAGS_model, [&](const auto& problem, const SavedModel& saved) {
    return ExportSavedModel(problem, saved, "xtfc_export " + saved.problem);
  });
}

}  // namespace
}  // namespace xtfc::cli

int main(int argc, char** argv) {
  xtfc::cli::Init(
      "Writes a saved xtfc model as a dependency-free C99 controller (<prefix>.h, <prefix>.c)."
      "\nUsage: xtfc_export --model=model.json --output_dir=DIR [--prefix=xtfc]",
      &argc, &argv);
  return xtfc::cli::ToolMain();
}
