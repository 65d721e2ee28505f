// The shared driver behind every problem's executable: flags in, one Solve(), results out.
//
// A driver's main builds its problem struct (ApplyProblemFlags for the flags every problem has,
// then its own), and returns Run(name, problem). Run owns the solver flags, named as Ceres names
// them, validates every flag before any work, solves, validates the result on held-out points,
// prints a one-screen summary and, with --output_dir, writes summary.json, loss_history.csv and
// value_grid.csv, each through a temporary file renamed into place only after everything worked.
//
// With --x0 / --mc_trajectories it also simulates the closed loop under the learned, LQR and
// (where known) exact policies (trajectories.csv), and --save_model writes the trained model.
//
// Exit codes: 0 success; 1 bad input (flags, problem, output directory); 2 the solve failed;
// 3 the result is not the stabilising solution of the HJB (a wrong branch); 5 the learned closed
// loop contradicts V (median |J - V| / V over --cost_gap_tolerance) or costs more than the
// limited LQR controller; 4 a loose fit (rms HJB residual over --fit_tolerance of the rms
// running cost) or a refinement that did not converge. With several, the first in the order
// 3, 5, 4; outputs are written in every one of them.

#ifndef XTFC_PROBLEMS_DRIVER_H_
#define XTFC_PROBLEMS_DRIVER_H_

#include <cstdint>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "xtfc/xtfc.h"

namespace xtfc::driver {

enum ExitCode {
  kSuccess = 0,
  kBadInput = 1,
  kSolveFailed = 2,
  kNotStabilising = 3,
  kLooseFit = 4,
  kClosedLoopContradicts = 5,
};

// Parses the command line (gflags) and starts glog. Unknown flags exit with a message.
void Init(const char* usage, int* argc, char*** argv);

// Prints "error: <message>" on stderr and returns kBadInput.
int Fail(const std::string& message);

// Writes text to path through a temporary file renamed into place: a failure leaves no file.
bool WriteFileAtomically(const std::string& path, const std::string& text, std::string* error);
// The same for several (path, text) files: every temporary first, then the renames.
bool WriteFilesAtomically(const std::vector<std::pair<std::string, std::string>>& files,
                          std::string* error);

// Comma-separated doubles; false with a reason on malformed input.
bool ParseList(const std::string& text, std::vector<double>* values, std::string* error);

// The value of --flag as exactly `size` numbers (one value is repeated when broadcast is true);
// false with "--flag: reason".
bool ParseVectorFlag(const char* flag, const std::string& text, int size, bool broadcast,
                     Eigen::VectorXd* values, std::string* error);

// Reads states (one per row, n comma-separated columns, an optional header) from path; names gets
// the header's names or x1..xn. Errors name --flag.
bool ReadStates(const char* flag, const std::string& path, int n, PointMatrix* states,
                std::vector<std::string>* names, std::string* error);

// The same a chunk at a time, for files larger than memory: Next gives up to max_rows states
// (0 at the end of the file) and fails on the first bad line with ReadStates' message.
class StateReader {
 public:
  bool Open(const char* flag, const std::string& path, int num_states, std::string* error);
  bool Next(int max_rows, PointMatrix* chunk, std::string* error);
  // Known once the first chunk is read.
  const std::vector<std::string>& names() const { return names_; }
  int64_t rows() const { return rows_; }

 private:
  std::ifstream in_;
  std::string prefix_, path_;
  int n_ = 0;
  int64_t rows_ = 0;
  int64_t line_number_ = 0;
  std::vector<std::string> names_;
};

// Sets the problem's flags to the values saved with a model, so that BuildProblem rebuilds the
// problem it was trained on.
bool RestoreProblemFlags(const SavedModel& saved, std::string* error);

// The statistics of a verification, four indented lines for a human summary.
std::string VerificationStatistics(const VerificationSummary& summary);
// Per start (verification.csv) and summarised (JSON) outcomes of a verification.
std::string VerificationCsv(const VerificationReport& report, int num_states);
std::string VerificationSummaryJson(const VerificationReport& report,
                                    const VerificationOptions& options);

// Warns on stderr how many states lie outside the model's training box; returns that count.
int WarnOutsideTrainingBox(const SavedModel& saved, const PointMatrix& states);
int CountOutsideTrainingBox(const SavedModel& saved, const PointMatrix& states);
void WarnOutsideTrainingBox(int64_t outside, int64_t total);

// Lower-cased copy, for Ceres' upper-case enum names.
std::string Lower(std::string s);

// The flags every problem shares, without a problem type: --domain_lower/--domain_upper,
// --control_weight, --control_limit, --u_min/--u_max. Each output is left untouched when its
// flag is not set.
bool ParseProblemFlags(int num_states, int num_controls, Eigen::VectorXd* lower,
                       Eigen::VectorXd* upper, Eigen::MatrixXd* control_weight,
                       ControlLimitType* limit_type, Eigen::VectorXd* u_min,
                       Eigen::VectorXd* u_max, std::string* error);

template <typename Problem>
bool ApplyProblemFlags(Problem* problem, std::string* error) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  Eigen::VectorXd lower = problem->domain.lower;
  Eigen::VectorXd upper = problem->domain.upper;
  Eigen::MatrixXd r = problem->control_weight;
  ControlLimits<m> limits = GetControlLimits(*problem);
  Eigen::VectorXd u_min = limits.lower;
  Eigen::VectorXd u_max = limits.upper;
  if (!ParseProblemFlags(n, m, &lower, &upper, &r, &limits.type, &u_min, &u_max, error)) {
    return false;
  }
  problem->domain.lower = lower;
  problem->domain.upper = upper;
  problem->control_weight = r;
  limits.lower = u_min;
  limits.upper = u_max;
  if constexpr (internal::HasControlLimits<Problem>::value) {
    problem->control_limits = limits;
  } else if (limits.type != ControlLimitType::kNone) {
    *error = "--control_limit: this problem has no control limits";
    return false;
  }
  if (!ValidateProblem(*problem, error)) return false;
  return true;
}

// Everything the non-template part needs to report a run.
struct RunRecord {
  std::string problem;
  int num_states = 0;
  int num_controls = 0;
  Eigen::VectorXd domain_lower;
  Eigen::VectorXd domain_upper;
  SolverOptions options;
  SimulationOptions simulation;
  SolverSummary summary;
  ValueModel model;
  ValidationReport validation;
  StabilityReport stability;
  PointMatrix validation_points;
  Eigen::MatrixXd validation_values;  // Validate()'s per-point columns
  PointMatrix starts;                 // closed-loop starts: --x0, then the Monte Carlo ones
  MonteCarloResult closed_loop;
  SublevelReport sublevel;            // inside the domain, judged on validation_points
  double validation_state_cost_rms = 0;  // rms r(x) on validation_points: the residual's scale
  // Against trajectory optimisation (--verify_starts > 0).
  VerificationOptions verify_options;
  PointMatrix verify_starts;
  VerificationReport verification;
};

// Flags to options; false with "--flag: reason".
bool OptionsFromFlags(SolverOptions* options, std::string* error);
bool SimulationFromFlags(SimulationOptions* options, std::string* error);
// --verify_* flags; starts gets --verify_starts points spread over the domain (corners first),
// none when it is 0.
bool VerificationFromFlags(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                           VerificationOptions* options, PointMatrix* starts, std::string* error);
// --x0 (default 0.9 times the domain's upper corner) and --mc_trajectories seeded uniform
// starts in the domain.
bool StartsFromFlags(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                     PointMatrix* starts, std::string* error);
// Creates --output_dir if needed and checks it and --save_model's directory are writable
// (before any work is done).
bool PrepareOutputs(std::string* error);
// Human summary on stdout; files under --output_dir and --save_model. Returns the exit code.
int Report(const RunRecord& record);
// Sets a flag's default before Init parses the command line: a driver's own defaults.
void SetDefault(const char* flag, const std::string& value);

template <typename Problem>
int Run(const std::string& name, const Problem& problem) {
  RunRecord record;
  record.problem = name;
  record.num_states = Problem::kNumStates;
  record.num_controls = Problem::kNumControls;
  record.domain_lower = problem.domain.lower;
  record.domain_upper = problem.domain.upper;
  std::string error;
  if (!ValidateProblem(problem, &error)) return Fail(error);
  if (!OptionsFromFlags(&record.options, &error)) return Fail(error);
  if (!SimulationFromFlags(&record.simulation, &error)) return Fail(error);
  if (!StartsFromFlags(record.domain_lower, record.domain_upper, &record.starts, &error)) {
    return Fail(error);
  }
  if (!VerificationFromFlags(record.domain_lower, record.domain_upper, &record.verify_options,
                             &record.verify_starts, &error)) {
    return Fail(error);
  }
  if (!PrepareOutputs(&error)) return Fail(error);

  if (!Solve(problem, record.options, &record.model, &record.summary)) {
    std::cerr << "error: " << record.summary.message << "\n";
    return kSolveFailed;
  }
  record.validation_points = ValidationPoints(record.domain_lower, record.domain_upper,
                                              record.options.model.seed);
  record.validation =
      Validate(problem, record.model, record.validation_points, &record.validation_values);
  double sum = 0;
  for (int i = 0; i < record.validation_points.rows(); ++i) {
    const double r = problem.StateCost(record.validation_points.row(i).data());
    sum += r * r;
  }
  record.validation_state_cost_rms =
      std::sqrt(sum / std::max<Eigen::Index>(1, record.validation_points.rows()));
  record.stability = CheckStability(problem, record.model);
  record.closed_loop = RunMonteCarlo(problem, record.model, record.starts, record.simulation);
  // Inside the domain: the training box of a trajectory region also holds corners no collocation
  // point reached, where V extrapolates.
  record.sublevel = SublevelSet(problem, record.model, record.domain_lower, record.domain_upper,
                                record.validation_points);
  if (record.verify_starts.rows() > 0) {
    record.verification =
        Verify(problem, record.model, record.verify_starts, record.verify_options);
  }
  return Report(record);
}

}  // namespace xtfc::driver

#endif  // XTFC_PROBLEMS_DRIVER_H_
