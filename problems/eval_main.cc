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

DEFINE_string(model, "", "A model saved by a driver's --save_model.");
DEFINE_string(points, "", "CSV file of states, one per row (header optional).");
DEFINE_string(out, "", "Output CSV (default: standard output).");

namespace xtfc::driver {
namespace {

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> fields;
  std::stringstream in(line);
  std::string field;
  while (std::getline(in, field, ',')) {
    const size_t a = field.find_first_not_of(" \t\r");
    const size_t b = field.find_last_not_of(" \t\r");
    fields.push_back(a == std::string::npos ? "" : field.substr(a, b - a + 1));
  }
  if (!line.empty() && line.back() == ',') fields.push_back("");
  return fields;
}

bool ToNumber(const std::string& s, double* value) {
  if (s.empty()) return false;
  char* end = nullptr;
  *value = std::strtod(s.c_str(), &end);
  return *end == '\0' && std::isfinite(*value);
}

// Reads n-column states; names gets the header's names or x1..xn.
bool ReadStates(const std::string& path, int n, PointMatrix* states,
                std::vector<std::string>* names, std::string* error) {
  std::ifstream in(path);
  if (!in) {
    *error = "--points: cannot open " + path;
    return false;
  }
  std::vector<double> values;
  names->clear();
  std::string line;
  int line_number = 0;
  int rows = 0;
  while (std::getline(in, line)) {
    ++line_number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::vector<std::string> fields = SplitCsv(line);
    if (static_cast<int>(fields.size()) != n) {
      *error = "--points: line " + std::to_string(line_number) + " has " +
               std::to_string(fields.size()) + " columns, the model has " + std::to_string(n) +
               " states";
      return false;
    }
    std::vector<double> row(n);
    bool numeric = true;
    for (int i = 0; i < n; ++i) numeric = numeric && ToNumber(fields[i], &row[i]);
    if (!numeric) {
      if (rows == 0 && names->empty()) {
        *names = fields;  // the header
        continue;
      }
      *error = "--points: line " + std::to_string(line_number) + " is not " + std::to_string(n) +
               " finite numbers";
      return false;
    }
    values.insert(values.end(), row.begin(), row.end());
    ++rows;
  }
  if (rows == 0) {
    *error = "--points: " + path + " holds no states";
    return false;
  }
  if (names->empty()) {
    for (int i = 0; i < n; ++i) names->push_back("x" + std::to_string(i + 1));
  }
  *states = Eigen::Map<PointMatrix>(values.data(), rows, n);
  return true;
}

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
  if (!ReadStates(FLAGS_points, n, &states, &names, &error)) return Fail(error);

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
  // Rebuild the problem through the drivers' own flags, as it was built for training.
  for (const auto& [name, value] : saved.problem_parameters) {
    if (gflags::SetCommandLineOption(name.c_str(), value.c_str()).empty()) {
      return Fail("--model: unknown or invalid problem parameter " + name + "=" + value);
    }
  }
  if (saved.problem == "double_integrator") return Evaluate<DoubleIntegrator>(saved);
  if (saved.problem == "nonlinear") return Evaluate<Nonlinear>(saved);
  if (saved.problem == "pendulum") return Evaluate<Pendulum>(saved);
  if (saved.problem == "detumbling") return Evaluate<Detumbling>(saved);
  return Fail("--model: unknown problem '" + saved.problem + "'");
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
