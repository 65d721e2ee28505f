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
DEFINE_string(prefix, "xtfc", "Prefix of the exported names and of the two files (a C identifier).");
DEFINE_string(input_matrix, "auto",
              "auto (fold B in where it is constant over the training box, else a hook), "
              "constant (fold it in; an error where it is not constant) or hook (the user "
              "supplies <prefix>_input_matrix).");
DECLARE_string(output_dir);

namespace xtfc::cli {
namespace {

template <typename Problem>
int ExportModel(const Problem& problem, const SavedModel& saved, CExportOptions options) {
  std::string error;
  options.description = "problem " + saved.problem + ", " +
                        std::to_string(Problem::kNumStates) + " states";
  CExport code;
  if (!ExportC(problem, saved.model, saved.training_lower, saved.training_upper, options, &code,
               &error)) {
    return Fail((error.rfind("input_matrix", 0) == 0 ? "--" : "--model: ") + error);
  }
  if (!PrepareOutputs(&error)) return Fail(error);
  const std::string base = FLAGS_output_dir + "/" + options.prefix;
  if (!WriteFilesAtomically({{base + ".h", code.header}, {base + ".c", code.source}}, &error)) {
    return Fail("--output_dir: " + error);
  }
  std::cout << "xtfc_export " << saved.problem << ": " << base << ".h, " << base << ".c ("
            << saved.model.num_hidden() << " neurons"
            << (code.input_matrix_hook ? "; supply " + options.prefix + "_input_matrix and " +
                                             options.prefix + "_input_matrixf"
                                       : "; B folded in")
            << ")\n";
  return kSuccess;
}

int ToolMain() {
  if (FLAGS_model.empty()) return Fail("--model: required");
  if (FLAGS_output_dir.empty()) return Fail("--output_dir: required");
  CExportOptions options;
  options.prefix = FLAGS_prefix;
  if (FLAGS_input_matrix == "auto") {
    options.input_matrix = InputMatrixExport::kAuto;
  } else if (FLAGS_input_matrix == "constant") {
    options.input_matrix = InputMatrixExport::kConstant;
  } else if (FLAGS_input_matrix == "hook") {
    options.input_matrix = InputMatrixExport::kHook;
  } else {
    return Fail("--input_matrix: unknown value '" + FLAGS_input_matrix +
                "' (choices: auto, constant, hook)");
  }
  std::string error;
  if (!options.IsValid(&error)) return Fail("--" + error);
  return RunOnSavedModel(FLAGS_model, [&](const auto& problem, const SavedModel& saved) {
    return ExportModel(problem, saved, options);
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
