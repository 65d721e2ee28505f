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
#include "problems/driver.h"
#include "problems/saved_model_tool.h"

DEFINE_string(model, "", "A model saved by a driver's --save_model.");
DEFINE_string(points, "", "CSV file of states, one per row (header optional).");
DEFINE_string(out, "", "Output CSV (default: standard output).");

namespace xtfc::driver {
namespace {

template <typename Problem>
int Evaluate(const Problem& problem, const SavedModel& saved) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  std::string error;
  StateReader reader;
  if (!reader.Open("points", FLAGS_points, n, &error)) return Fail(error);
  // --out is written next to its final name and renamed into place once every row is done, so
  // a bad line leaves no file; standard output streams.
  const std::string temporary =
      FLAGS_out.empty() ? "" : FLAGS_out + ".tmp-" + std::to_string(getpid());
  std::ofstream file;
  if (!temporary.empty()) {
    file.open(temporary, std::ios::binary | std::ios::trunc);
    if (!file) return Fail("--out: cannot write " + FLAGS_out);
  }
  std::ostream& out = temporary.empty() ? std::cout : file;
  auto fail = [&](const std::string& message) {
    if (!temporary.empty()) {
      file.close();
      std::remove(temporary.c_str());
    }
    return Fail(message);
  };

  const Policy<Problem> policy(problem, saved.model);
  // Rows per batch: large enough for the batch evaluation's matrix products, small enough that
  // memory does not grow with the file.
  constexpr int kChunk = 4096;
  PointMatrix states;
  Eigen::VectorXd values;
  Eigen::MatrixXd controls, gradients;
  std::string text;
  char number[32];
  auto put = [&](double value) {
    // Shortest representation that reads back to the same double.
    const std::to_chars_result r = std::to_chars(number, number + sizeof(number), value);
    text.append(number, r.ptr);
  };
  int64_t outside = 0;
  for (bool first = true;; first = false) {
    if (!reader.Next(kChunk, &states, &error)) return fail(error);
    if (first) {
      for (const std::string& name : reader.names()) text += name + ",";
      text += "V";
      for (int i = 0; i < n; ++i) text += ",dV_dx" + std::to_string(i + 1);
      for (int k = 0; k < m; ++k) text += ",u" + std::to_string(k + 1);
      text += "\n";
    }
    if (states.rows() == 0) break;
    outside += CountOutsideTrainingBox(saved, states);
    policy.EvaluateBatch(states.transpose(), &values, &controls, &gradients);
    if (!values.allFinite() || !controls.allFinite() || !gradients.allFinite()) {
      int r = 0;
      while (std::isfinite(values[r]) && controls.col(r).allFinite() &&
             gradients.col(r).allFinite()) {
        ++r;
      }
      return fail("--model: V or u is not finite at the state (" +
                  std::to_string(states(r, 0)) + (n > 1 ? ", ..." : "") + ") of --points, row " +
                  std::to_string(reader.rows() - states.rows() + r + 1));
    }
    for (int r = 0; r < states.rows(); ++r) {
      for (int i = 0; i < n; ++i) {
        put(states(r, i));
        text += ',';
      }
      put(values[r]);
      for (int i = 0; i < n; ++i) {
        text += ',';
        put(gradients(i, r));
      }
      for (int k = 0; k < m; ++k) {
        text += ',';
        put(controls(k, r));
      }
      text += '\n';
    }
    out << text;
    text.clear();
    if (!out) return fail(temporary.empty() ? "cannot write to standard output"
                                            : "--out: cannot write " + FLAGS_out);
  }
  out << text;
  WarnOutsideTrainingBox(outside, reader.rows());
  if (temporary.empty()) {
    out.flush();
    return out ? kSuccess : Fail("cannot write to standard output");
  }
  file.close();
  if (!file || std::rename(temporary.c_str(), FLAGS_out.c_str()) != 0) {
    std::remove(temporary.c_str());
    return Fail("--out: cannot write " + FLAGS_out);
  }
  return kSuccess;
}

int Main() {
  if (FLAGS_model.empty()) return Fail("--model: required");
  if (FLAGS_points.empty()) return Fail("--points: required");
  return RunOnSavedModel(FLAGS_model, [](const auto& problem, const SavedModel& saved) {
    return Evaluate(problem, saved);
  });
}

}  // namespace
}  // namespace xtfc::driver

int main(int argc, char** argv) {
  xtfc::driver::Init(
      "Evaluates a saved xtfc model: V, its gradient and the control at each state of a CSV "
      "file.\nUsage: xtfc_eval --model=model.json --points=states.csv [--out=values.csv]",
      &argc, &argv);
  return xtfc::driver::Main();
}
