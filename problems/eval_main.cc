// xtfc_eval: evaluates a saved model (a driver's --save_model) on states read from a CSV file,
// or simulates its closed loop.
//
//   xtfc_eval --model=model.json --points=states.csv [--out=values.csv]
//   xtfc_eval --model=model.json --x0=x1,..,xn [--mc_trajectories=K] [--output_dir=D]
//
// states.csv: one state per row, n columns, an optional header. The output CSV has a header: the
// state columns (the input's names, or x1..xn), then V, dV_dx1..dV_dxn and u1..um, each number
// in the shortest form that reads back to the same double. The file is streamed in chunks
// through Policy::EvaluateBatch, so its size is not bounded by memory. With the closed-loop flags
// (--x0, --mc_trajectories, --horizon, ...) instead of --points it runs the model's closed loop
// and the limited LQR's as a driver does after its solve (SimulateSavedModel): trajectories.csv
// and closed_loop.json under --output_dir, exit 5 where the loop contradicts V or does worse
// than the LQR.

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
  const std::string closed_loop = ClosedLoopFlagGiven();
  if (FLAGS_points.empty() && closed_loop.empty()) {
    return Fail("--points: required (or --x0 / --mc_trajectories for the closed loop)");
  }
  if (!FLAGS_points.empty() && !closed_loop.empty()) {
    return Fail("--" + closed_loop + ": simulates the closed loop; evaluate --points in "
                "another run");
  }
  if (!closed_loop.empty() && !FLAGS_out.empty()) {
    return Fail("--out: only with --points (the closed loop writes to --output_dir)");
  }
  if (!FLAGS_points.empty() && FlagGiven("output_dir")) {
    return Fail("--output_dir: not with --points, which writes to --out (or standard output)");
  }
  std::string error;
  if (!RejectExportFlags(&error, "xtfc_eval")) return Fail(error);
  return RunOnSavedModel(FLAGS_model, [&](const auto& problem, const SavedModel& saved) {
    if (!closed_loop.empty()) {
      return SimulateSavedModel(problem, saved, "xtfc_eval " + saved.problem);
    }
    return EvaluateModel(problem, saved, FLAGS_model, FLAGS_points, FLAGS_out);
  });
}

}  // namespace
}  // namespace xtfc::cli

int main(int argc, char** argv) {
  xtfc::cli::Init(
      "Evaluates a saved xtfc model: V, its gradient and the control at each state of a CSV "
      "file, or simulates its closed loop.\nUsage: xtfc_eval --model=model.json "
      "--points=states.csv [--out=values.csv] | --model=model.json --x0=X [--mc_trajectories=K] "
      "[--output_dir=D]",
      &argc, &argv);
  return xtfc::cli::ToolMain();
}
