// xtfc_latency: how fast a learned controller evaluates, through the library and exported to C.
//
//   xtfc_latency [--calls=200000] [--repetitions=5] [--cc=cc]
//
// For models of 2 states / 100 neurons (Problem 1) and 6 states / 1000 and 2000 neurons (three
// double integrators, 3 controls), with random beta: microseconds per state of the library's
// two passes (Value, then Control), its one pass (Policy::Evaluate), its batch (EvaluateBatch,
// states per second, one thread), and of the exported C (xtfc_export's code, compiled here with
// -O2, with -O2 -DXTFC_NO_TARGET_CLONES (one build for baseline x86-64, no dispatch) and with
// -O3 -march=native, double and float, called through a function pointer). Best of
// --repetitions. It prints figures and never asserts.

#include <dlfcn.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "gflags/gflags.h"
#include "problems/double_integrator.h"
#include "xtfc/c_export.h"
#include "xtfc/policy.h"
#include "xtfc/sampling.h"

DEFINE_int32(calls, 200000, "Calls per timing (one state each).");
DEFINE_int32(repetitions, 5, "Timings per figure; the best is reported.");
DEFINE_string(cc, "cc", "The C compiler for the exported code.");

namespace xtfc {
namespace {

// Three double integrators: 6 states, 3 controls, constant B, [-1, 1]^6.
struct Integrators {
  static constexpr int kNumStates = 6;
  static constexpr int kNumControls = 3;
  Eigen::Matrix3d control_weight = Eigen::Matrix3d::Identity();
  Box<6> domain;
  template <typename T>
  void Drift(const T* x, T* a) const {
    for (int i = 0; i < 3; ++i) {
      a[2 * i] = x[2 * i + 1];
      a[2 * i + 1] = T(0.0);
    }
  }
  template <typename T>
  void InputMatrix(const T*, T* b) const {
    for (int i = 0; i < 18; ++i) b[i] = T(0.0);
    for (int i = 0; i < 3; ++i) b[(2 * i + 1) * 3 + i] = T(1.0);
  }
  template <typename T>
  T StateCost(const T* x) const {
    T r = T(0.0);
    for (int i = 0; i < 6; ++i) r += x[i] * x[i];
    return r;
  }
};

using Clock = std::chrono::steady_clock;

// Best of --repetitions of seconds per call of f(k).
template <typename F>
double Best(int calls, F&& f) {
  double best = 1e300;
  for (int r = 0; r < FLAGS_repetitions; ++r) {
    const auto start = Clock::now();
    for (int k = 0; k < calls; ++k) f(k);
    best = std::min(best, std::chrono::duration<double>(Clock::now() - start).count() / calls);
  }
  return best;
}

volatile double sink = 0;  // keeps the timed work alive

template <typename Problem>
ValueModel RandomModel(const Problem& problem, int num_hidden) {
  ValueModelOptions options;
  options.num_hidden = num_hidden;
  ValueModel model(options, (problem.domain.upper - problem.domain.lower) / 2);
  std::mt19937_64 engine(1);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int j = 0; j < num_hidden; ++j) (*model.mutable_beta())[j] = normal(engine);
  return model;
}

// The exported controller compiled with flags, or nulls with a message.
struct Loaded {
  void* handle = nullptr;
  int (*policy)(const double*, double*, double*) = nullptr;
  int (*policyf)(const float*, float*, float*) = nullptr;
};

Loaded Compile(const CExport& code, const std::string& tag, const std::string& flags) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("xtfc_latency_" + std::to_string(getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / "xtfc.h") << code.header;
  std::ofstream(dir / "xtfc.c") << code.source;
  const fs::path so = dir / (tag + ".so");
  const std::string command = FLAGS_cc + " -std=c99 " + flags + " -fPIC -shared -o " +
                              so.string() + " " + (dir / "xtfc.c").string() + " -lm";
  Loaded l;
  if (std::system(command.c_str()) != 0) {
    std::cerr << "xtfc_latency: " << command << " failed\n";
    return l;
  }
  l.handle = dlopen(so.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (l.handle == nullptr) return l;
  l.policy = reinterpret_cast<decltype(l.policy)>(dlsym(l.handle, "xtfc_policy"));
  l.policyf = reinterpret_cast<decltype(l.policyf)>(dlsym(l.handle, "xtfc_policyf"));
  fs::remove_all(dir);
  return l;
}

template <typename Problem>
void Row(const std::string& name, int num_hidden) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  const Problem problem;
  const ValueModel model = RandomModel(problem, num_hidden);
  const Policy<Problem> policy(problem, model);
  // A ring of states, so the timings do not see one state's cached result.
  const PointMatrix points = SamplePoints(Sampling::kUniform, problem.domain.lower,
                                          problem.domain.upper, 1024, 3);
  const int calls = std::max(1000, static_cast<int>(FLAGS_calls * 100.0 / num_hidden / n * 2));
  double u[m];
  const double two_pass = Best(calls, [&](int k) {
    const double* x = points.row(k & 1023).data();
    sink = policy.Value(x);
    policy.Control(x, u);
    sink = u[0];
  });
  const double one_pass = Best(calls, [&](int k) {
    sink = policy.Evaluate(points.row(k & 1023).data(), u);
    sink = u[0];
  });
  const Eigen::MatrixXd states = points.transpose();
  Eigen::VectorXd values;
  Eigen::MatrixXd controls;
  const int batches = std::max(2, calls / 1024);
  const double batch = Best(batches, [&](int) {
    policy.EvaluateBatch(states, &values, &controls);
    sink = values[0];
  }) / 1024;
  CExport code;
  std::string error;
  CExportOptions options;
  ExportC(problem, model, problem.domain.lower, problem.domain.upper, options, &code, &error);
  std::vector<double> c_times;
  const std::pair<const char*, const char*> builds[] = {
      {"o2", "-O2"}, {"o2_one", "-O2 -DXTFC_NO_TARGET_CLONES"}, {"o3", "-O3 -march=native"}};
  for (const auto& [tag, flags] : builds) {
    const Loaded l = Compile(code, tag, flags);
    if (l.policy == nullptr || l.policyf == nullptr) {
      c_times.insert(c_times.end(), {0.0, 0.0});
      continue;
    }
    std::vector<float> xf(points.size());
    for (int r = 0; r < points.rows(); ++r) {
      for (int i = 0; i < n; ++i) xf[r * n + i] = static_cast<float>(points(r, i));
    }
    double v;
    c_times.push_back(Best(calls, [&](int k) {
      l.policy(points.row(k & 1023).data(), u, &v);
      sink = v + u[0];
    }));
    float uf[m], vf;
    c_times.push_back(Best(calls, [&](int k) {
      l.policyf(xf.data() + (k & 1023) * n, uf, &vf);
      sink = vf + uf[0];
    }));
    dlclose(l.handle);
  }
  std::cout << std::setprecision(3) << "| " << name << " | " << 1e6 * two_pass << " | "
            << 1e6 * one_pass << " | " << 1e-6 / batch << " | " << 1e6 * c_times[0] << " | "
            << 1e6 * c_times[1] << " | " << 1e6 * c_times[2] << " | " << 1e6 * c_times[3] << " | "
            << 1e6 * c_times[4] << " | " << 1e6 * c_times[5] << " |\n";
}

}  // namespace
}  // namespace xtfc

int main(int argc, char** argv) {
  gflags::SetUsageMessage("Times a learned controller's evaluation: library and exported C.");
  gflags::ParseCommandLineFlags(&argc, &argv, true);
  if (argc > 1 || FLAGS_calls < 1 || FLAGS_repetitions < 1) {
    std::cerr << "error: usage: xtfc_latency [--calls=N] [--repetitions=N] [--cc=cc]\n";
    return 1;
  }
  std::cout << "| model | library V then u, us | library one pass, us | library batch, "
               "million states/s | C -O2 double, us | C -O2 float, us | C -O2 one build, double, us | "
               "C -O2 one build, float, us | C -O3 -march=native double, us | C -O3 -march=native "
               "float, us |\n"
               "|---|---|---|---|---|---|---|---|---|---|\n";
  xtfc::Row<xtfc::DoubleIntegrator>("2 states, 100 neurons", 100);
  xtfc::Row<xtfc::Integrators>("6 states, 1000 neurons", 1000);
  xtfc::Row<xtfc::Integrators>("6 states, 2000 neurons", 2000);
  return 0;
}
