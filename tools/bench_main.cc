// xtfc_bench: compares Ceres solver settings (and xtfc's) on one problem at given sizes.
//
//   xtfc_bench --problem=detumbling --num_hidden=400,1000 --num_points=25000
//       --settings="; linear_solver=dense_normal_cholesky dense_linear_algebra_library=lapack"
//       --repetitions=3 --csv=bench.csv
//
// A setting is a space-separated list of driver flags (name=value, the drivers' names and
// values), settings are separated by ';', and the empty setting is the drivers' defaults: a row
// of the table pastes back into a driver's command line. Every run is a fresh child process
// (fork), so its peak resident memory is its own. For each size the tool also times the dense
// algebra of one Gauss-Newton step on this machine, J^T J by BLAS dsyrk plus its Cholesky
// (dpotrf), and prints each setting's seconds per iteration as a multiple of it. It prints
// figures and never asserts.
//
//   xtfc_bench --driver=path/to/my_driver --num_hidden=200 --num_points=2000 --settings="; a=b"
//
// benches a problem xtfc does not know, a user's driver built on xtfc::cli::Main: each run is
// that program with the size, the setting's flags (its own parameters among them) and
// --mc_trajectories=0, measured from the summary.json and loss_history.csv it writes.

#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fcntl.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "gflags/gflags.h"
#include "nlohmann/json.hpp"
#include "xtfc/cli.h"
#include "problems/paper_cli.h"
#include "problems/registry.h"

DEFINE_string(problem, "detumbling", "double_integrator, nonlinear, pendulum, detumbling or "
                                     "attitude (give it as --problem=NAME; the driver's defaults "
                                     "apply).");
DEFINE_string(settings, "", "Settings to compare, ';'-separated; each a space-separated list "
                            "of driver flags name=value (empty: the defaults).");
DEFINE_int32(repetitions, 3, "Runs per size and setting (median and min-max are reported).");
DEFINE_string(csv, "", "Also write the table as CSV here.");
DEFINE_string(driver, "", "A driver built on xtfc::cli::Main (a user's problem) to bench instead "
                          "of --problem: each run executes it with the setting's flags.");

extern "C" {
void dsyrk_(const char* uplo, const char* trans, const int* n, const int* k, const double* alpha,
            const double* a, const int* lda, const double* beta, double* c, const int* ldc);
void dpotrf_(const char* uplo, const int* n, double* a, const int* lda, int* info);
}

namespace xtfc::cli {
namespace {

struct Measurement {
  bool ok = false;
  std::string error;
  int iterations = 0;
  double warm = 0, refine = 0, total = 0, final_cost = 0, accuracy = 0;
  // Median over Ceres iterations 1.. of iteration_time_in_seconds and linear_solver_iterations
  // (0 without iterations): an iteration's own cost, without the refinement's set-up.
  double per_iteration = 0, linear_iterations = 0;
  bool relative_value_error = false;  // accuracy is max |V - V*| / max |V*|, else max |res|
  double peak_mb = 0;
  // The options as run, for the CSV: minimizer, strategy or direction, linear solver, dense
  // library, preconditioner, Jacobian, whitened, threads (comma-separated, Ceres' names).
  std::string options;
  std::string problem;  // the problem's name, as the run reports it
  int exit_code = 0;  // a driver's (--driver): a verdict (3, 4, 5) still measured the run
};

// The CSV's option columns for options.
std::string OptionColumns(const SolverOptions& options) {
  const ceres::Solver::Options& c = options.ceres;
  const bool trust_region = c.minimizer_type == ceres::TRUST_REGION;
  return Lower(ceres::MinimizerTypeToString(c.minimizer_type)) + "," +
         Lower(trust_region ? ceres::TrustRegionStrategyTypeToString(c.trust_region_strategy_type)
                            : ceres::LineSearchDirectionTypeToString(c.line_search_direction_type)) +
         "," + Lower(ceres::LinearSolverTypeToString(c.linear_solver_type)) + "," +
         Lower(ceres::DenseLinearAlgebraLibraryTypeToString(c.dense_linear_algebra_library_type)) +
         "," + Lower(ceres::PreconditionerTypeToString(c.preconditioner_type)) + "," +
         JacobianTypeToString(options.jacobian) + "," + (options.whiten ? "true" : "false") + "," +
         std::to_string(c.num_threads);
}

std::vector<std::string> Split(const std::string& text, char separator) {
  std::vector<std::string> parts;
  std::stringstream in(text);
  std::string part;
  while (std::getline(in, part, separator)) parts.push_back(part);
  if (!text.empty() && text.back() == separator) parts.push_back("");
  if (text.empty()) parts.push_back("");
  return parts;
}

std::string Trim(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t");
  if (a == std::string::npos) return "";
  return s.substr(a, s.find_last_not_of(" \t") - a + 1);
}

// Applies "name=value name=value" to the flags; false with a reason.
bool ApplySetting(const std::string& setting, std::string* error) {
  for (const std::string& raw : Split(setting, ' ')) {
    std::string item = Trim(raw);
    if (item.empty()) continue;
    if (item.rfind("--", 0) == 0) item = item.substr(2);
    const size_t eq = item.find('=');
    if (eq == std::string::npos) {
      *error = "--settings: '" + item + "' is not name=value";
      return false;
    }
    const std::string name = item.substr(0, eq), value = item.substr(eq + 1);
    if (gflags::SetCommandLineOption(name.c_str(), value.c_str()).empty()) {
      *error = "--settings: unknown flag or bad value in '" + item + "'";
      return false;
    }
  }
  return true;
}

// 0 for no values (a run without Ceres iterations).
double Median(std::vector<double> values) {
  return values.empty() ? 0 : internal::Median(values);
}

template <typename Problem>
Measurement Measure() {
  Measurement m;
  Problem problem;
  SolverOptions options;
  if (!ProblemFromFlags(&problem, &m.error)) return m;
  ApplyDriverDefaults(problem);
  if (!OptionsFromFlags(Problem::kNumStates, &options, &m.error)) return m;
  ValueModel model;
  SolverSummary summary;
  if (!Solve(problem, options, &model, &summary)) {
    m.error = summary.message;
    return m;
  }
  // The drivers' assessment without its simulations (the bench reports accuracy, not the loop).
  AssessmentOptions assess;
  assess.seed = options.model.seed;
  assess.sublevel_set = false;
  const ValidationReport v = Assess(problem, model, assess, &summary.lqr).validation;
  m.ok = true;
  m.problem = FLAGS_problem;
  m.options = OptionColumns(options);
  m.iterations = summary.iterations;
  m.warm = summary.warm_start_seconds + summary.policy_iteration_seconds;
  m.refine = summary.refine_seconds;
  m.total = summary.total_seconds;
  m.final_cost = summary.final_cost;
  std::vector<double> seconds, linear;
  for (size_t k = 1; k < summary.ceres.iterations.size(); ++k) {
    seconds.push_back(summary.ceres.iterations[k].iteration_time_in_seconds);
    linear.push_back(summary.ceres.iterations[k].linear_solver_iterations);
  }
  m.per_iteration = Median(seconds);
  m.linear_iterations = Median(linear);
  m.relative_value_error = v.has_exact_value;
  m.accuracy = v.has_exact_value ? v.max_abs_value_error / v.max_abs_exact_value
                                 : v.max_abs_residual;
  return m;
}

Measurement MeasureProblem() {
  Measurement m;
  VisitProblem(FLAGS_problem, [&](auto problem) { m = Measure<decltype(problem)>(); });
  return m;
}

// One run in a child process; the result comes back through a pipe.
Measurement RunChild(const std::string& setting, int num_hidden, int num_points) {
  int fds[2];
  Measurement m;
  if (pipe(fds) != 0) {
    m.error = "pipe failed";
    return m;
  }
  std::cout.flush();
  const pid_t pid = fork();
  if (pid == 0) {
    close(fds[0]);
    FLAGS_minloglevel = 3;  // Ceres' warnings would interleave with the table; errors come back
    Measurement r;
    gflags::SetCommandLineOption("num_hidden", std::to_string(num_hidden).c_str());
    gflags::SetCommandLineOption("num_points", std::to_string(num_points).c_str());
    if (ApplySetting(setting, &r.error)) r = MeasureProblem();
    std::ostringstream out;
    out << std::setprecision(17) << r.ok << " " << r.iterations << " " << r.warm << " "
        << r.refine << " " << r.total << " " << r.final_cost << " " << r.accuracy << " "
        << r.per_iteration << " " << r.linear_iterations << " " << r.relative_value_error << " "
        << (r.options.empty() ? "-" : r.options) << " " << r.error;
    const std::string text = out.str();
    if (write(fds[1], text.data(), text.size()) < 0) _exit(2);
    close(fds[1]);
    _exit(0);
  }
  close(fds[1]);
  std::string text;
  char buffer[4096];
  ssize_t got;
  while ((got = read(fds[0], buffer, sizeof(buffer))) > 0) text.append(buffer, got);
  close(fds[0]);
  int status = 0;
  struct rusage usage;
  wait4(pid, &status, 0, &usage);
  std::istringstream in(text);
  in >> m.ok >> m.iterations >> m.warm >> m.refine >> m.total >> m.final_cost >> m.accuracy >>
      m.per_iteration >> m.linear_iterations >> m.relative_value_error >> m.options;
  std::getline(in, m.error);
  m.error = Trim(m.error);
  if (!in && text.empty()) m.error = "the run crashed (status " + std::to_string(status) + ")";
  m.peak_mb = usage.ru_maxrss / 1024.0;  // kilobytes on Linux
  return m;
}

// The setting's items as flags: "a=b --c=d" -> {"--a=b", "--c=d"}.
std::vector<std::string> SettingFlags(const std::string& setting) {
  std::vector<std::string> flags;
  for (const std::string& raw : Split(setting, ' ')) {
    const std::string item = Trim(raw);
    if (!item.empty()) flags.push_back(item.rfind("--", 0) == 0 ? item : "--" + item);
  }
  return flags;
}

// Reads what a driver's run wrote to dir into m; false with m.error.
bool ReadDriverRun(const std::string& dir, Measurement* m) {
  std::ifstream file(dir + "/summary.json");
  const nlohmann::json j = nlohmann::json::parse(file, nullptr, false);
  if (j.is_discarded()) {
    m->error = "--driver: wrote no readable summary.json";
    return false;
  }
  try {
    const nlohmann::json& t = j.at("timing_s");
    const nlohmann::json& s = j.at("solver");
    const nlohmann::json& settings = j.at("settings");
    const nlohmann::json& v = j.at("validation");
    m->problem = j.at("problem").get<std::string>();
    m->iterations = s.at("iterations").get<int>();
    m->warm = t.at("warm_start").get<double>() + t.at("policy_iteration").get<double>();
    m->refine = t.at("refine").get<double>();
    m->total = t.at("total").get<double>();
    m->final_cost = s.at("final_cost").is_number() ? s.at("final_cost").get<double>() : NAN;
    m->relative_value_error = v.contains("max_abs_exact_value");
    m->accuracy = m->relative_value_error ? v.at("max_abs_value_error").get<double>() /
                                                v.at("max_abs_exact_value").get<double>()
                                          : v.at("max_abs_residual").get<double>();
    const std::string minimizer = settings.at("minimizer").get<std::string>();
    m->options = minimizer + "," +
                 settings.at(minimizer == "trust_region" ? "trust_region_strategy"
                                                         : "line_search_direction")
                     .get<std::string>() +
                 "," + settings.at("linear_solver").get<std::string>() + "," +
                 settings.at("dense_linear_algebra_library").get<std::string>() + "," +
                 settings.at("preconditioner").get<std::string>() + "," +
                 s.at("jacobian").get<std::string>() + "," +
                 (s.at("whitened").get<bool>() ? "true" : "false") + "," +
                 std::to_string(settings.at("num_threads").get<int64_t>());
  } catch (const nlohmann::json::exception& e) {
    m->error = std::string("--driver: summary.json lacks a field: ") + e.what();
    return false;
  }
  // Ceres' iterations 1..: iteration_seconds and linear_solver_iterations.
  std::ifstream history(dir + "/loss_history.csv");
  std::string line;
  std::getline(history, line);  // header
  std::vector<double> seconds, linear;
  while (std::getline(history, line)) {
    const std::vector<std::string> cells = Split(line, ',');
    if (cells.size() < 6 || cells[0] == "0") continue;
    seconds.push_back(std::atof(cells[4].c_str()));
    linear.push_back(std::atof(cells[5].c_str()));
  }
  m->per_iteration = Median(seconds);
  m->linear_iterations = Median(linear);
  m->ok = true;
  return true;
}

// One run of --driver: the program with the size, the setting and --mc_trajectories=0, in a
// child process (its peak memory is its own), measured from the files it writes to a temporary
// directory. A verdict exit (3, 4, 5) still measured the run; 1 (bad input) and 2 did not.
Measurement RunDriver(const std::string& setting, int num_hidden, int num_points) {
  Measurement m;
  char dir_template[] = "/tmp/xtfc_bench_XXXXXX";
  if (mkdtemp(dir_template) == nullptr) {
    m.error = "cannot create a temporary directory";
    return m;
  }
  const std::string dir = dir_template;
  std::vector<std::string> args = {FLAGS_driver, "--num_hidden=" + std::to_string(num_hidden),
                                   "--num_points=" + std::to_string(num_points),
                                   "--mc_trajectories=0"};
  for (const std::string& flag : SettingFlags(setting)) args.push_back(flag);
  args.push_back("--output_dir=" + dir);
  std::cout.flush();
  const pid_t pid = fork();
  if (pid == 0) {
    const int null = open("/dev/null", O_WRONLY);
    const int err = open((dir + "/stderr").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (null < 0 || err < 0 || dup2(null, 1) < 0 || dup2(err, 2) < 0) _exit(126);
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  struct rusage usage;
  wait4(pid, &status, 0, &usage);
  m.peak_mb = usage.ru_maxrss / 1024.0;  // kilobytes on Linux
  m.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream err(dir + "/stderr");
  std::string line, error_line;
  while (std::getline(err, line)) {
    if (line.rfind("error: ", 0) == 0 && error_line.empty()) error_line = line.substr(7);
  }
  if (m.exit_code == 127) {
    m.error = "--driver: cannot run " + FLAGS_driver;
  } else if (m.exit_code == 0 || m.exit_code >= 3) {
    ReadDriverRun(dir, &m);
  } else {
    m.error = error_line.empty() ? "exit " + std::to_string(m.exit_code) : error_line;
  }
  std::error_code ignored;
  std::filesystem::remove_all(dir, ignored);
  return m;
}

// Seconds of J^T J (dsyrk, M x N) plus its Cholesky (dpotrf), median of three.
double GaussNewtonAlgebraSeconds(int rows, int cols) {
  std::vector<double> j(static_cast<size_t>(rows) * cols), c(static_cast<size_t>(cols) * cols);
  std::mt19937_64 engine(1);
  std::uniform_real_distribution<double> u(-1, 1);
  for (double& v : j) v = u(engine);
  std::vector<double> times;
  for (int r = 0; r < 3; ++r) {
    const auto start = std::chrono::steady_clock::now();
    const double one = 1, zero = 0;
    dsyrk_("L", "T", &cols, &rows, &one, j.data(), &rows, &zero, c.data(), &cols);
    for (int k = 0; k < cols; ++k) c[static_cast<size_t>(k) * cols + k] += rows;  // SPD
    int info = 0;
    dpotrf_("L", &cols, c.data(), &cols, &info);
    times.push_back(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  std::sort(times.begin(), times.end());
  return times[1];
}

// Comma-separated positive integers taken out of argv before gflags sees it (the drivers'
// --num_hidden and --num_points are single integers; here they are lists).
bool TakeList(const char* name, int* argc, char** argv, std::vector<int>* values,
              std::string* error) {
  const std::string prefix = std::string("--") + name + "=";
  for (int i = 1; i < *argc; ++i) {
    if (std::string(argv[i]).rfind(prefix, 0) != 0) continue;
    values->clear();
    for (const std::string& item : Split(std::string(argv[i]).substr(prefix.size()), ',')) {
      char* end = nullptr;
      const long v = std::strtol(item.c_str(), &end, 10);
      if (item.empty() || *end != '\0' || v <= 0 || v > 100000000) {
        *error = prefix.substr(0, prefix.size() - 1) + ": '" + item +
                 "' is not a positive integer";
        return false;
      }
      values->push_back(static_cast<int>(v));
    }
    for (int k = i; k + 1 < *argc; ++k) argv[k] = argv[k + 1];
    --*argc;
    --i;
  }
  return true;
}

std::string Describe(const std::string& setting) {
  return Trim(setting).empty() ? "(defaults)" : Trim(setting);
}

int BenchMain(const std::vector<int>& sizes_hidden, const std::vector<int>& sizes_points) {
  const bool driver = !FLAGS_driver.empty();
  std::string error;
  if (!FLAGS_csv.empty() && !CheckWritableFile("csv", FLAGS_csv, &error)) return Fail(error);
  const std::vector<std::string> problems = ProblemNames();
  if (driver) {
    if (access(FLAGS_driver.c_str(), X_OK) != 0 || std::filesystem::is_directory(FLAGS_driver)) {
      return Fail("--driver: " + FLAGS_driver + " is not an executable file");
    }
    if (FlagGiven("problem")) {
      return Fail("--problem: not with --driver, whose problem is its own");
    }
  } else if (std::find(problems.begin(), problems.end(), FLAGS_problem) == problems.end()) {
    std::string choices;
    for (const std::string& name : problems) choices += (choices.empty() ? "" : ", ") + name;
    return Fail("--problem: unknown value '" + FLAGS_problem + "' (choices: " + choices + ")");
  }
  if (FLAGS_repetitions < 1) return Fail("--repetitions: must be at least 1");
  int num_states = 0;
  VisitProblem(FLAGS_problem, [&](auto problem) { num_states = decltype(problem)::kNumStates; });
  const std::vector<std::string> settings = Split(FLAGS_settings, ';');
  const std::string title = driver ? std::filesystem::path(FLAGS_driver).filename().string()
                                   : FLAGS_problem;
  // Check every setting up front against this program's flags (FlagSaver restores them
  // afterwards); a driver, which has flags of its own, checks them itself on its first run.
  for (const std::string& setting : settings) {
    if (driver) break;
    gflags::FlagSaver saver;
    std::string error;
    SolverOptions options;
    if (!ApplySetting(setting, &error)) return Fail(error);
    if (!OptionsFromFlags(num_states, &options, &error)) {
      return Fail("--settings '" + Trim(setting) + "': " + error);
    }
  }
  std::ostringstream csv;
  csv << "problem,num_hidden,num_points,setting,minimizer,strategy_or_direction,linear_solver,"
         "dense_linear_algebra_library,preconditioner,jacobian,whitened,num_threads,iterations,"
         "linear_solver_iterations,warm_start_s,refine_s,total_s,total_min_s,total_max_s,"
         "s_per_iteration,x_gauss_newton_algebra,final_cost,"
         "accuracy,accuracy_kind,peak_rss_mb\n";
  for (int num_hidden : sizes_hidden) {
    for (int num_points : sizes_points) {
      const double algebra = GaussNewtonAlgebraSeconds(num_points, num_hidden);
      std::cout << "\n### " << title << ", " << num_hidden << " neurons x " << num_points
                << " points\n\nDense algebra of one Gauss-Newton step on this machine (dsyrk "
                   "J^T J + dpotrf): "
                << std::setprecision(3) << algebra << " s\n\n"
                << "| setting | iterations (linear) | warm start + PI s | refine s | "
                   "total s (min-max) | s/iteration | x GN algebra | final cost | accuracy | "
                   "peak RSS MB |\n"
                << "|---|---|---|---|---|---|---|---|---|---|\n";
      for (size_t index = 0; index < settings.size(); ++index) {
        const std::string& setting = settings[index];
        std::vector<Measurement> runs;
        for (int r = 0; r < FLAGS_repetitions; ++r) {
          runs.push_back(driver ? RunDriver(setting, num_hidden, num_points)
                                : RunChild(setting, num_hidden, num_points));
          if (driver && runs.back().exit_code == 1) {
            return Fail("--settings '" + Trim(setting) + "': " + runs.back().error);
          }
        }
        if (!runs[0].ok) {
          std::cout << "| `" << Describe(setting) << "` | failed: " << runs[0].error
                    << " | | | | | | | | |\n";
          continue;
        }
        std::vector<double> warm, refine, total, peak, per_iterations;
        for (const auto& m : runs) {
          per_iterations.push_back(m.per_iteration);
          warm.push_back(m.warm);
          refine.push_back(m.refine);
          total.push_back(m.total);
          peak.push_back(m.peak_mb);
        }
        const Measurement& m = runs[0];
        const double per_iteration = internal::Median(per_iterations);
        const double lo = *std::min_element(total.begin(), total.end());
        const double hi = *std::max_element(total.begin(), total.end());
        std::cout << std::setprecision(3) << "| `" << Describe(setting) << "` | " << m.iterations
                  << " (" << m.linear_iterations << ") | " << internal::Median(warm) << " | " << internal::Median(refine) << " | " << internal::Median(total)
                  << " (" << lo << "-" << hi << ") | " << per_iteration << " | "
                  << per_iteration / algebra << " | " << m.final_cost << " | " << m.accuracy
                  << (m.relative_value_error ? " (rel. V error" : " (max residual")
                  << (m.exit_code != 0 ? ", exit " + std::to_string(m.exit_code) : "") << ") | "
                  << std::setprecision(4) << *std::max_element(peak.begin(), peak.end())
                  << " |\n";
        std::cout.flush();
        // The CSV names the options as run in Ceres' vocabulary.
        csv << m.problem << "," << num_hidden << "," << num_points << ",\"" << Describe(setting)
            << "\"," << std::setprecision(6) << m.options << ",";
        csv << m.iterations << "," << m.linear_iterations << "," << internal::Median(warm) << "," << internal::Median(refine) << ","
            << internal::Median(total) << "," << lo << "," << hi << "," << per_iteration << ","
            << per_iteration / algebra << "," << m.final_cost << "," << m.accuracy << ","
            << (m.relative_value_error ? "relative_value_error" : "max_residual") << ","
            << *std::max_element(peak.begin(), peak.end()) << "\n";
      }
    }
  }
  if (!FLAGS_csv.empty()) {
    std::string error;
    if (!WriteFileAtomically(FLAGS_csv, csv.str(), &error)) return Fail("--csv: " + error);
    std::cout << "\nwrote " << FLAGS_csv << "\n";
  }
  return kSuccess;
}

}  // namespace
}  // namespace xtfc::cli

int main(int argc, char** argv) {
  std::vector<int> hidden = {1000}, points = {25000};
  std::string error;
  if (!xtfc::cli::TakeList("num_hidden", &argc, argv, &hidden, &error) ||
      !xtfc::cli::TakeList("num_points", &argc, argv, &points, &error)) {
    std::cerr << "error: " << error << "\n";
    return 1;
  }
  // The chosen problem's driver defaults, before the command line can override them.
  const std::string problem = xtfc::cli::FlagOnCommandLine(argc, argv, "problem");
  // An unknown name registers nothing; BenchMain reports it. A --driver has its own.
  if (xtfc::cli::FlagOnCommandLine(argc, argv, "driver").empty()) {
    xtfc::cli::PrepareProblemFlags(problem.empty() ? FLAGS_problem : problem);
  }
  xtfc::cli::Init(
      "Compares solver settings on one xtfc problem at given sizes.\nUsage: xtfc_bench "
      "--problem=NAME --num_hidden=N1,N2 --num_points=M1,M2 --settings='a=b c=d; e=f' | "
      "xtfc_bench --driver=PROGRAM ... (a driver built on xtfc::cli::Main)",
      &argc, &argv);
  return xtfc::cli::BenchMain(hidden, points);
}
