// xtfc_eval: evaluates a saved model (a driver's --save_model) on states read from a CSV file.
//
//   xtfc_eval --model=model.json --points=states.csv [--out=values.csv]
//
// states.csv: one state per row, n columns, an optional header. The output CSV has a header: the
// state columns (the input's names, or x1..xn), then V, dV_dx1..dV_dxn and u1..um, each number
// in the shortest form that reads back to the same double. The file is streamed in chunks
// through Policy::EvaluateBatch, so its size is not bounded by memory.

#include <unistd.h>

#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "gflags/gflags.h"
#include "xtfc/cli.h"
#include "problems/saved_model_tool.h"

DECLARE_string(model);
DECLARE_string(points);
DECLARE_string(out);

namespace xtfc::cli {
namespace {

int ToolMain() {
  if (FLAGS_model.empty()) return Fail("--model: required");
  if (FLAGS_points.empty()) return Fail("--points: required");
  std::string error;
  if (!RejectExportFlags(&error)) return Fail(error);
  return RunOnSavedModel(FLAGS_model, [](const auto& problem, const SavedModel& saved) {
    return EvaluateModel(problem, saved, FLAGS_points, FLAGS_out);
  });
}

}  // namespace
}  // namespace xtfc::cli

int main(int argc, char** argv) {
  xtfc::cli::Init(
      "Evaluates a saved xtfc model: V, its gradient and the control at each state of a CSV "
      "file.\nUsage: xtfc_eval --model=model.json --points=states.csv [--out=values.csv]",
      &argc, &argv);
  return xtfc::cli::ToolMain();
}
