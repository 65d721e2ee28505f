// xtfc_eval: evaluates a saved model (a driver's --save_model) on states read from a CSV file.
//
//   xtfc_eval --model=model.json --points=states.csv [--out=values.csv]
//
// states.csv: one state per row, n columns, an optional header. The output CSV has a header: the
// state columns (the input's names, or x1..xn), then V, dV_dx1..dV_dxn and u1..um.

#include <cmath>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "gflags/gflags.h"
#include "problems/driver.h"
#include "problems/problem_flags.h"
#include "problems/registry.h"

DEFINE_string(model, "", "A model saved by a driver's --save_model.");
DEFINE_string(points, "", "CSV file of states, one per row (header optional).");
DEFINE_string(out, "", "Output CSV (default: standard output).");

namespace xtfc::driver {
namespace {

template <typename Problem>
int Evaluate(const SavedModel& saved) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  Problem problem;
  std::string error;
  if (!BuildProblem(&problem, &error)) return Fail("--model: its problem parameters: " + error);
  if (saved.model.num_states() != n || saved.num_controls != m) {
    return Fail("--model: " + saved.problem + " has " + std::to_string(n) + " states and " +
                std::to_string(m) + " controls, the file " +
                std::to_string(saved.model.num_states()) + " and " +
                std::to_string(saved.num_controls));
  }
  PointMatrix states;
  std::vector<std::string> names;
  if (!ReadStates("points", FLAGS_points, n, &states, &names, &error)) return Fail(error);
  WarnOutsideTrainingBox(saved, states);

  const Policy<Problem> policy(problem, saved.model);
  std::ostringstream out;
  out << std::setprecision(17);
  for (const std::string& name : names) out << name << ",";
  out << "V";
  for (int i = 0; i < n; ++i) out << ",dV_dx" << i + 1;
  for (int k = 0; k < m; ++k) out << ",u" << k + 1;
  out << "\n";
  for (int r = 0; r < states.rows(); ++r) {
    const double* x = states.row(r).data();
    double vx[n], u[m];
    policy.Gradient(x, vx);
    policy.ControlFromGradient(x, vx, u);
    for (int i = 0; i < n; ++i) out << x[i] << ",";
    out << policy.Value(x);
    for (int i = 0; i < n; ++i) out << "," << vx[i];
    for (int k = 0; k < m; ++k) out << "," << u[k];
    out << "\n";
  }
  if (FLAGS_out.empty()) {
    std::cout << out.str();
    return kSuccess;
  }
  if (!WriteFileAtomically(FLAGS_out, out.str(), &error)) return Fail("--out: " + error);
  return kSuccess;
}

int Main() {
  if (FLAGS_model.empty()) return Fail("--model: required");
  if (FLAGS_points.empty()) return Fail("--points: required");
  SavedModel saved;
  std::string error;
  if (!LoadModel(FLAGS_model, &saved, &error)) return Fail("--model: " + error);
  if (!RestoreProblemFlags(saved, &error)) return Fail(error);
  int code = kBadInput;
  if (!VisitProblem(saved.problem, [&](auto problem) {
        code = Evaluate<decltype(problem)>(saved);
      })) {
    return Fail("--model: unknown problem '" + saved.problem + "'");
  }
  return code;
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
