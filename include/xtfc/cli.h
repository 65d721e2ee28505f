// The command-line layer: a whole driver for any problem, the paper's or a user's, from one call.
//
//   int main(int argc, char** argv) { return xtfc::cli::Main<MyProblem>(argc, argv); }
//
// Main (at the end) builds the problem from the flags (ApplyProblemFlags for the flags every
// problem has, after its own), and solves it with Run; with --model it evaluates or verifies a
// saved model of the same problem instead. Run owns the solver flags, named as Ceres names them,
// validates every flag before any work, solves, validates the result on held-out points, prints
// a one-screen summary and, with --output_dir, writes summary.json, loss_history.csv and
// value_grid.csv, published as one set after everything worked (PublishOutputSet).
// With --x0 / --mc_trajectories it also simulates the closed loop under the learned, LQR and
// (where known) exact policies (trajectories.csv), with --verify_starts it checks V and the closed
// loop against trajectory optimisation, and --save_model writes the trained model.
//
// Link xtfc::cli (it brings gflags; the flags are defined in src/cli.cc).
//
// Exit codes: 0 success; 1 bad input (flags, problem, output directory); 2 the solve failed;
// 3 the result is not the stabilising solution of the HJB (a wrong branch); 5 the learned closed
// loop contradicts V (median |J - V| / V over --cost_gap_tolerance) or costs more than the
// limited LQR controller; 4 a loose fit (rms HJB residual over --fit_tolerance of the rms
// running cost) or a refinement that did not converge. With several, the first in the order
// 3, 5, 4; outputs are written in every one of them.

#ifndef XTFC_CLI_H_
#define XTFC_CLI_H_

#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "Eigen/Core"
#include "gflags/gflags.h"
#include "glog/logging.h"
#include "xtfc/assessment.h"
#include "xtfc/xtfc.h"

namespace xtfc::cli {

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

// Sets a flag's default (and its value, where the command line did not give one): a driver's
// own defaults.
void SetDefault(const char* flag, const std::string& value);

// Writes text to path through a temporary file renamed into place: a failure leaves no file.
bool WriteFileAtomically(const std::string& path, const std::string& text, std::string* error);
// The same for several (path, text) files: every temporary first, then the renames.
bool WriteFilesAtomically(const std::vector<std::pair<std::string, std::string>>& files,
                          std::string* error);

// Where an output directory keeps its published sets: <directory>/.xtfc/run-<id>/ holds one
// run's files, <directory>/.xtfc/current links to the published one, and each output
// <directory>/<name> is a link to .xtfc/current/<name>.
inline constexpr char kOutputStore[] = ".xtfc";

// Publishes (name, text) files into directory (created if needed) as one set, in one step: the
// files are written to a new run directory, then the "current" link is swapped to it by one
// rename. A reader, and a process killed at any moment, sees the whole previous set or the whole
// new one; the previous set's outputs that this one does not have disappear with it. Leftovers
// of killed runs are removed by the next publish. Other files in the directory are not touched;
// a plain file in an output's place (a directory written before sets were published this way) is
// adopted as the previous set first. Names are plain file names.
bool PublishOutputSet(const std::string& directory,
                      const std::vector<std::pair<std::string, std::string>>& files,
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

// The flags every problem has: --domain_lower/--domain_upper, --control_weight, --control_limit,
// --u_min/--u_max (ApplyProblemFlags). A problem's own parameters are its declaration's
// (parameters.h).
std::vector<std::string> SharedProblemParameters();

// Makes each declared parameter a flag of this program, with the parameter's current text as its
// default: only the problem a driver runs has its parameters among the driver's flags, so another
// problem's (--mass to the double integrator) is an unknown flag. Call before Init; a name that
// is already a flag is a programming error.
void RegisterParameterFlags(const ParameterList& parameters);
// Sets each parameter given on the command line through its declaration (and checks the pairs
// that exclude each other); false with "--name: reason".
bool ParametersFromFlags(const ParameterList& parameters, std::string* error);
// True when the flag called name was given on the command line (or set by a program).
bool FlagGiven(const std::string& name);

// The statistics of a verification, four or more indented lines for a human summary, with the
// starts of the largest V error and of the largest excess over the limited LQR.
std::string VerificationStatistics(const VerificationReport& report);
// Per start (verification.csv) and summarised (JSON) outcomes of a verification; the JSON
// carries a basis fit of it under basis_fit when one is given.
std::string VerificationCsv(const VerificationReport& report, int num_states);
std::string VerificationSummaryJson(const VerificationReport& report,
                                    const VerificationOptions& options,
                                    const BasisFitReport* basis_fit = nullptr);

// Warns on stderr how many states lie outside the model's training box; returns that count.
int WarnOutsideTrainingBox(const SavedModel& saved, const PointMatrix& states);
int CountOutsideTrainingBox(const SavedModel& saved, const PointMatrix& states);
void WarnOutsideTrainingBox(int64_t outside, int64_t total);

// Lower-cased copy, for Ceres' upper-case enum names.
std::string Lower(std::string s);

// The text of a problem parameter by name, "" where it is not given.
using ParameterLookup = std::function<std::string(const std::string& name)>;
// The command line's: a shared problem flag's value.
std::string SharedFlagValue(const std::string& name);

// The parameters every problem shares, without a problem type: domain_lower/domain_upper,
// control_weight, control_limit, u_min/u_max, from lookup. Each output is left untouched when
// its parameter is not given. Errors name the parameter as a flag (--u_max: ...).
bool ParseProblemParameters(int num_states, int num_controls, const ParameterLookup& lookup,
                            Eigen::VectorXd* lower, Eigen::VectorXd* upper,
                            Eigen::MatrixXd* control_weight, ControlLimitType* limit_type,
                            Eigen::VectorXd* u_min, Eigen::VectorXd* u_max, std::string* error);

// The shared parameters from lookup onto problem, then ValidateProblem.
template <typename Problem>
bool ApplySharedParameters(const ParameterLookup& lookup, Problem* problem, std::string* error) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  Eigen::VectorXd lower = problem->domain.lower;
  Eigen::VectorXd upper = problem->domain.upper;
  Eigen::MatrixXd r = problem->control_weight;
  ControlLimits<m> limits = GetControlLimits(*problem);
  Eigen::VectorXd u_min = limits.lower;
  Eigen::VectorXd u_max = limits.upper;
  if (!ParseProblemParameters(n, m, lookup, &lower, &upper, &r, &limits.type, &u_min, &u_max,
                              error)) {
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

// The shared problem flags onto problem (ApplySharedParameters from the command line).
template <typename Problem>
bool ApplyProblemFlags(Problem* problem, std::string* error) {
  return ApplySharedParameters(SharedFlagValue, problem, error);
}

// A problem from the command line: its declared parameters, then the shared flags.
template <typename Problem>
bool ProblemFromFlags(Problem* problem, std::string* error) {
  const ParameterList parameters = DeclaredParameters(problem);
  for (const Parameter& p : parameters.parameters()) {
    if (!p.excludes.empty() && FlagGiven(p.name) && FlagGiven(p.excludes)) {
      *error = "--" + p.name + ": give either --" + p.name + " or --" + p.excludes + ", not both";
      return false;
    }
  }
  return ParametersFromFlags(parameters, error) && ApplyProblemFlags(problem, error);
}

// Everything that defines problem's instance, as text: its declared parameters (but aliases) and
// the shared ones at their values (the domain, R row-major, the limit and its bounds where the
// problem has limits). What a saved model records; ProblemFromParameterValues reads it back.
template <typename Problem>
std::map<std::string, std::string> ProblemParameterValues(const Problem& problem) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  Problem copy = problem;
  std::map<std::string, std::string> values;
  const ParameterList declared = DeclaredParameters(&copy);
  for (const Parameter& p : declared.parameters()) {
    const std::string text = p.get();
    if (!text.empty()) values[p.name] = text;
  }
  values["domain_lower"] = FormatNumbers(problem.domain.lower.data(), n);
  values["domain_upper"] = FormatNumbers(problem.domain.upper.data(), n);
  const Eigen::Matrix<double, m, m, (m == 1 ? Eigen::ColMajor : Eigen::RowMajor)> r =
      problem.control_weight;
  values["control_weight"] = FormatNumbers(r.data(), m * m);
  if constexpr (internal::HasControlLimits<Problem>::value) {
    const ControlLimits<m>& limits = problem.control_limits;
    values["control_limit"] = ControlLimitTypeToString(limits.type);
    if (limits.type != ControlLimitType::kNone) {
      values["u_min"] = FormatNumbers(limits.lower.data(), m);
      values["u_max"] = FormatNumbers(limits.upper.data(), m);
    }
  }
  return values;
}

// Whether a name that problem does not declare may stand in a model file at this value (older
// files recorded every paper problem's parameters at their defaults).
using ToleratedParameter = std::function<bool(const std::string& name, const std::string& value)>;

// problem (from its defaults) with values applied: its declared parameters through their
// declaration, then the shared ones. An empty value is one not given. Any other name is an
// error unless tolerate accepts it: a model file sets nothing but its problem's parameters.
// Errors: "'name' is not a parameter of the <problem_name> problem", "--name: reason".
template <typename Problem>
bool ProblemFromParameterValues(const std::map<std::string, std::string>& values,
                                const std::string& problem_name,
                                const ToleratedParameter& tolerate, Problem* problem,
                                std::string* error) {
  const ParameterList parameters = DeclaredParameters(problem);
  const std::vector<std::string> shared = SharedProblemParameters();
  std::map<std::string, std::string> shared_values;
  for (const auto& [name, text] : values) {
    const Parameter* p = parameters.Find(name);
    const bool is_shared = std::find(shared.begin(), shared.end(), name) != shared.end();
    if (p == nullptr && !is_shared) {
      if (tolerate && tolerate(name, text)) continue;
      *error = "'" + name + "' is not a parameter of the " + problem_name + " problem";
      return false;
    }
    if (text.empty()) continue;
    if (is_shared) {
      shared_values[name] = text;
      continue;
    }
    std::string reason;
    if (!p->set(text, &reason)) {
      *error = "--" + name + ": " + reason;
      return false;
    }
  }
  return ApplySharedParameters(
      [&shared_values](const std::string& name) {
        const auto it = shared_values.find(name);
        return it == shared_values.end() ? std::string() : it->second;
      },
      problem, error);
}

// True when Problem has DriverDefaults(): the solver settings its driver starts from, as
// (flag, value) pairs.
template <typename Problem, typename = void>
struct HasDriverDefaults : std::false_type {};
template <typename Problem>
struct HasDriverDefaults<Problem,
                         std::void_t<decltype(std::declval<const Problem&>().DriverDefaults())>>
    : std::true_type {};

// Sets the defaults of the flags problem.DriverDefaults() names, but of none given on the
// command line: before Init, so that --help shows them, and again once the problem is built,
// for a default that depends on its parameters (the pendulum's lambda on its limit).
template <typename Problem>
void ApplyDriverDefaults(const Problem& problem) {
  if constexpr (HasDriverDefaults<Problem>::value) {
    for (const auto& [flag, value] : problem.DriverDefaults()) {
      if (!FlagGiven(flag)) SetDefault(flag.c_str(), value);
    }
  }
}

// Everything the non-template part needs to report a run.
struct RunRecord {
  std::string problem;
  std::map<std::string, std::string> parameters;  // ProblemParameterValues, saved with the model
  int num_states = 0;
  int num_controls = 0;
  Eigen::VectorXd domain_lower;
  Eigen::VectorXd domain_upper;
  SolverOptions options;
  SimulationOptions simulation;
  SolverSummary summary;
  ValueModel model;
  PointMatrix starts;  // closed-loop starts: --x0, then the Monte Carlo ones
  // Against trajectory optimisation (--verify_starts > 0).
  VerificationOptions verify_options;
  PointMatrix verify_starts;
  Assessment assessment;  // Assess() from these starts
  std::optional<BasisFitReport> basis_fit;  // --basis_fit: of assessment.verification
};

// The value of --name (or -name, or "--name value") on the command line, its last occurrence,
// or "" without one: for a main that picks what to run from a flag before Main parses them
// (xtfc_chain's length, xtfc_bench's problem).
std::string FlagOnCommandLine(int argc, char** argv, const std::string& name);

// Flags to options for a problem of num_states states (sizes and scale left at 0 resolved by
// SolverOptions::ForDimension); false with "--flag: reason".
bool OptionsFromFlags(int num_states, SolverOptions* options, std::string* error);
// --horizon=0 takes the rollouts' horizon from lqr (RolloutHorizon).
bool SimulationFromFlags(SimulationOptions* options, std::string* error,
                         const LqrResult* lqr = nullptr);
// --verify_* flags; starts gets --verify_starts points spread over the domain (corners first),
// none when it is 0.
bool VerificationFromFlags(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                           VerificationOptions* options, PointMatrix* starts, std::string* error);
// --basis_fit needs a verification of at least two holdouts' worth of starts; false with the
// reason otherwise.
bool BasisFitFromFlags(int64_t starts, std::string* error);
// With --basis_fit, the model's features refitted to the report's J_opt (FitBasisToOptimum, its
// held-out starts drawn from --seed), and with --basis_sizes fresh bases drawn over the model's
// domain lower..upper; nothing without it or without starts.
std::optional<BasisFitReport> BasisFitIfAsked(const ValueModel& model,
                                              const VerificationReport& report,
                                              const Eigen::VectorXd& lower,
                                              const Eigen::VectorXd& upper);
// --x0 (default 0.9 times the domain's upper corner) and --mc_trajectories seeded uniform
// starts in the domain.
bool StartsFromFlags(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                     PointMatrix* starts, std::string* error);

// How many of its half widths a start may lie outside the training box (StartError). V is fitted
// in the box (the training region grows it to 3 domain half widths at most), so beyond this its
// value and its policy are extrapolation; further out the trajectory optimiser's horizons and
// meshes grow with the start's scale, and then it meets dynamics that overflow, where Ceres logs
// its own lines and gives up (README, bad input).
constexpr double kMaxStartOffset = 10;

// Why x cannot start a closed loop or a trajectory optimisation, or "" if it can: the running
// cost r(x) and the dynamics A(x), B(x) must be finite there and, given a policy, V, grad V, u
// and the closed loop's A(x) + B(x) u; and x must lie within kMaxStartOffset half widths of
// the box lower..upper, which box names ("the model's training box", or "the domain" before
// training).
template <typename Problem>
std::string StartError(const Problem& problem, const Policy<Problem>* policy,
                       const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                       const std::string& box, const double* x) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  if (!std::isfinite(problem.StateCost(x))) return "the running cost r(x) is not finite there";
  Eigen::Matrix<double, n, 1> a;
  Eigen::Matrix<double, n, m, (m == 1 ? Eigen::ColMajor : Eigen::RowMajor)> b;
  problem.Drift(x, a.data());
  problem.InputMatrix(x, b.data());  // row-major, B_ik = b[i * m + k] (problem.h)
  if (!a.allFinite() || !b.allFinite()) return "the dynamics A(x), B(x) are not finite there";
  if (policy != nullptr) {
    Eigen::Matrix<double, m, 1> u;
    Eigen::Matrix<double, n, 1> vx;
    const double v = policy->Evaluate(x, u.data(), vx.data());
    if (!std::isfinite(v) || !u.allFinite() || !vx.allFinite()) {
      return "the model's V, grad V or u is not finite there";
    }
    if (!(a + b * u).allFinite()) {
      return "the closed loop's x' = A(x) + B(x) u(x) is not finite there";
    }
  }
  double offset = 0;
  for (int i = 0; i < n; ++i) {
    // Halves first: upper - lower may overflow.
    const double half = 0.5 * upper[i] - 0.5 * lower[i];
    offset = std::max(offset, std::max(lower[i] - x[i], x[i] - upper[i]) / half);
  }
  if (offset > kMaxStartOffset) {
    std::ostringstream why;
    why << std::setprecision(3) << "it lies " << offset << " half widths outside " << box
        << " (at most " << std::setprecision(6) << kMaxStartOffset
        << "), far from where V is fitted";
    return why.str();
  }
  return "";
}

// StartError for the closed loop's starts (--x0, then the --mc_trajectories ones): false with
// "--x0: ..." or "--mc_trajectories: start k: ..." for the first that cannot start.
template <typename Problem>
bool CheckClosedLoopStarts(const Problem& problem, const Policy<Problem>* policy,
                           const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                           const std::string& box, const PointMatrix& starts,
                           std::string* error) {
  for (int r = 0; r < starts.rows(); ++r) {
    const std::string why = StartError(problem, policy, lower, upper, box, starts.row(r).data());
    if (!why.empty()) {
      *error = (r == 0 ? std::string("--x0: ")
                       : "--mc_trajectories: start " + std::to_string(r) + ": ") + why;
      return false;
    }
  }
  return true;
}

// Checks, before any work is done, that --output_dir can be created or written (no directory in
// an output's place) and that --save_model can be written; creates nothing.
bool PrepareOutputs(std::string* error);
// A file that --flag will write once the work is done: refused now unless its directory exists
// and is writable, and the path is not a directory, a link or any other non-regular file, nor
// one of the inputs' files (pairs of flag name and path).
bool CheckWritableFile(const std::string& flag, const std::string& path, std::string* error,
                       const std::vector<std::pair<std::string, std::string>>& inputs = {});
// A library reason ("option: why", naming SolverOptions' options) as a flag's ("--flag: why"):
// the options are named like their flags, except those in the table in cli.cc.
std::string OptionMessageAsFlag(const std::string& reason);
// Human summary on stdout; files under --output_dir and --save_model. Returns the exit code.
int Report(const RunRecord& record);

// Solves problem with the solver flags and reports it (name: in the saved model and messages).
template <typename Problem>
int Run(const std::string& name, const Problem& problem) {
  RunRecord record;
  record.problem = name;
  record.parameters = ProblemParameterValues(problem);
  record.num_states = Problem::kNumStates;
  record.num_controls = Problem::kNumControls;
  record.domain_lower = problem.domain.lower;
  record.domain_upper = problem.domain.upper;
  std::string error;
  if (!ValidateProblem(problem, &error)) return Fail(error);
  if (!OptionsFromFlags(Problem::kNumStates, &record.options, &error)) return Fail(error);
  // The one LQR of the run serves --horizon=0, the solvability check, the solve and (through the
  // summary) the assessment.
  const LqrResult lqr = SolveLqr(problem);
  if (!SimulationFromFlags(&record.simulation, &error, &lqr)) return Fail(error);
  if (!StartsFromFlags(record.domain_lower, record.domain_upper, &record.starts, &error) ||
      !CheckClosedLoopStarts<Problem>(problem, nullptr, record.domain_lower, record.domain_upper,
                                      "the domain", record.starts, &error)) {
    return Fail(error);
  }
  if (!VerificationFromFlags(record.domain_lower, record.domain_upper, &record.verify_options,
                             &record.verify_starts, &error) ||
      !BasisFitFromFlags(record.verify_starts.rows(), &error)) {
    return Fail(error);
  }
  // What Solve would refuse is bad input: refused here, before any work and any output.
  if (!CheckSolvable(problem, record.options, &error, &lqr)) {
    return Fail(OptionMessageAsFlag(error));
  }
  if (!PrepareOutputs(&error)) return Fail(error);

  if (!Solve(problem, record.options, &record.model, &record.summary, &lqr)) {
    std::cerr << "error: " << record.summary.message << "\n";
    return kSolveFailed;
  }
  AssessmentOptions assess;
  assess.seed = record.options.model.seed;
  assess.closed_loop_starts = record.starts;
  assess.simulation = record.simulation;
  assess.verify_starts = record.verify_starts;
  assess.verification = record.verify_options;
  record.assessment = Assess(problem, record.model, assess, &record.summary.lqr);
  record.basis_fit = BasisFitIfAsked(record.model, record.assessment.verification,
                                     problem.domain.lower, problem.domain.upper);
  return Report(record);
}


// The outcome of a verification (Verify) on stdout under title, verification.csv and .json under
// --output_dir, and its exit code: kSolveFailed where the optimiser failed at some start,
// kClosedLoopContradicts where V is off the optimum (median over --cost_gap_tolerance) or the
// learned closed loop does worse than the limited LQR somewhere, else kSuccess.
// With --basis_fit and a saved model, it also refits the model's features (and --basis_sizes'
// fresh bases) to J_opt (FitBasisToOptimum) and reports that on stdout and in verification.json
// under basis_fit; the exit code is unchanged.
int ReportVerification(const std::string& title, const VerificationReport& report,
                       const VerificationOptions& options, int num_states,
                       const SavedModel* saved = nullptr);

// The closed-loop flags. On a saved model they ask for its closed loop (SimulateSavedModel).
inline constexpr const char* kClosedLoopFlags[] = {
    "x0", "mc_trajectories", "horizon", "output_step", "ode_abs_tolerance", "ode_rel_tolerance",
    "convergence_tolerance"};
// The first of kClosedLoopFlags given on the command line, or "" without one.
std::string ClosedLoopFlagGiven();

// The closed loop from runs' starts on stdout under title (as a driver prints it), with its
// verdicts; trajectories.csv and closed_loop.json (summary.json's closed_loop) under
// --output_dir. Exit code kClosedLoopContradicts where median |J - V| / V is over
// --cost_gap_tolerance or the learned loop does worse than the limited LQR from some start.
int ReportClosedLoop(const std::string& title, const MonteCarloResult& runs,
                     const SimulationOptions& simulation, const LqrResult& lqr, int num_states,
                     int num_controls);

// A saved model's closed loop from --x0 (default 0.9 times the domain's upper corner) and
// --mc_trajectories uniform starts in its domain, over --horizon, beside the limited LQR's: what
// a driver simulates after its solve, for a controller already trained.
template <typename Problem>
int SimulateSavedModel(const Problem& problem, const SavedModel& saved,
                       const std::string& title) {
  std::string error;
  const LqrResult lqr = SolveLqr(problem);
  SimulationOptions simulation;
  if (!SimulationFromFlags(&simulation, &error, &lqr)) return Fail(error);
  PointMatrix starts;
  const Policy<Problem> policy(problem, saved.model);
  if (!StartsFromFlags(saved.domain_lower, saved.domain_upper, &starts, &error) ||
      !CheckClosedLoopStarts(problem, &policy, saved.training_lower, saved.training_upper,
                             "the model's training box", starts, &error)) {
    return Fail(error);
  }
  if (!PrepareOutputs(&error)) return Fail(error);
  WarnOutsideTrainingBox(saved, starts);
  const MonteCarloResult runs = RunMonteCarlo(problem, saved.model, starts, simulation, &lqr);
  return ReportClosedLoop(title, runs, simulation, lqr, Problem::kNumStates,
                          Problem::kNumControls);
}

// --model, --points and --out: a saved model and what to do with it (Main, xtfc_eval).
struct SavedModelFlags {
  std::string model;
  std::string points;
  std::string out;
  std::string save_model;  // --save_model, which a run on a saved model refuses
  bool export_c = false;   // --export_c: write the model as C99 (ExportSavedModel)
};
SavedModelFlags GetSavedModelFlags();

// --prefix and --input_matrix as export options, with --output_dir required; false with
// "--flag: reason".
bool ExportOptionsFromFlags(CExportOptions* options, std::string* error);
// Without a saved model the export flags would be silently ignored: false with "--flag: ..." for
// the first one given.
bool RejectExportFlags(std::string* error, const std::string& tool = "");
// Writes code's pair to --output_dir/<prefix>.{h,c} (both or neither) and says so under title.
int WriteExport(const CExport& code, const CExportOptions& options, const std::string& title,
                int num_hidden);

// A saved model of problem as a dependency-free C99 controller under --output_dir (ExportC, with
// --prefix and --input_matrix); its exit code.
template <typename Problem>
int ExportSavedModel(const Problem& problem, const SavedModel& saved, const std::string& title) {
  std::string error;
  CExportOptions options;
  if (!ExportOptionsFromFlags(&options, &error)) return Fail(error);
  options.description = "problem " + saved.problem + ", " +
                        std::to_string(Problem::kNumStates) + " states";
  CExport code;
  if (!ExportC(problem, saved.model, saved.training_lower, saved.training_upper, options, &code,
               &error)) {
    return Fail((error.rfind("input_matrix", 0) == 0 ? "--" : "--model: ") + error);
  }
  return WriteExport(code, options, title, saved.model.num_hidden());
}

// Beside --model a training flag (one of this layer's, other than the shared problem parameters
// and those that act on a saved model: --model, --points, --out, --output_dir, --seed,
// --verify_*, --fit_tolerance, --cost_gap_tolerance, kClosedLoopFlags) would be silently
// ignored. False, with "--name: ..." in *error, for the first one set.
bool RejectTrainingFlags(std::string* error);

// V, grad V and u of a saved model at each state of the CSV file points, as CSV on out_path
// (standard output when empty): the state columns (the input's names, or x1..xn), then V,
// dV_dx1..dV_dxn and u1..um, each number in the shortest form that reads back to the same double.
// Streamed in chunks through Policy::EvaluateBatch, so the file's size is not bounded by memory;
// out_path is written next to its final name and renamed into place once every row is done.
template <typename Problem>
int EvaluateModel(const Problem& problem, const SavedModel& saved, const std::string& model_path,
                  const std::string& points, const std::string& out_path) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  std::string error;
  if (!out_path.empty() &&
      !CheckWritableFile("out", out_path, &error, {{"points", points}, {"model", model_path}})) {
    return Fail(error);
  }
  StateReader reader;
  if (!reader.Open("points", points, n, &error)) return Fail(error);
  // --out is written next to its final name and renamed into place once every row is done, so
  // a bad line leaves no file; standard output streams.
  const std::string temporary =
      out_path.empty() ? "" : out_path + ".tmp-" + std::to_string(getpid());
  std::ofstream file;
  if (!temporary.empty()) {
    file.open(temporary, std::ios::binary | std::ios::trunc);
    if (!file) return Fail("--out: cannot write " + out_path);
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
      std::ostringstream where;
      where << std::setprecision(6) << "(" << states(r, 0) << (n > 1 ? ", ..." : "") << ")";
      return fail("--points: row " + std::to_string(reader.rows() - states.rows() + r + 1) +
                  ": the model's V or u is not finite at the state " + where.str());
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
                                            : "--out: cannot write " + out_path);
  }
  out << text;
  WarnOutsideTrainingBox(outside, reader.rows());
  if (temporary.empty()) {
    out.flush();
    return out ? kSuccess : Fail("cannot write to standard output");
  }
  file.close();
  if (!file || std::rename(temporary.c_str(), out_path.c_str()) != 0) {
    std::remove(temporary.c_str());
    return Fail("--out: cannot write " + out_path);
  }
  return kSuccess;
}


// Rebuilds the problem a model was saved from, from the problem's defaults and the file's
// parameters through the problem's declaration (ProblemFromParameterValues: no flag is set), then
// build(problem, error) where given, and checks the file's shapes against the problem type and
// its quadratic part against the rebuilt problem's (CheckQuadratic). path names the file in
// messages.
template <typename Problem>
bool ProblemFromSavedModel(const std::string& path, const SavedModel& saved,
                           const ToleratedParameter& tolerate,
                           const std::function<bool(Problem*, std::string*)>& build,
                           Problem* problem, std::string* error) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  if (!ProblemFromParameterValues(saved.problem_parameters, saved.problem, tolerate, problem,
                                  error) ||
      (build && !build(problem, error))) {
    *error = "--model: its problem parameters: " + *error;
    return false;
  }
  if (saved.model.num_states() != n || saved.num_controls != m) {
    *error = "--model: " + saved.problem + " has " + std::to_string(n) + " states and " +
             std::to_string(m) + " controls, the file " +
             std::to_string(saved.model.num_states()) + " and " +
             std::to_string(saved.num_controls);
    return false;
  }
  if (!CheckQuadratic(*problem, saved.model, error)) {
    *error = "--model: " + path + " (a " + saved.problem + " model): " + *error;
    return false;
  }
  return true;
}

// True when Problem has a static kName.
template <typename Problem, typename = void>
struct HasProblemName : std::false_type {};
template <typename Problem>
struct HasProblemName<Problem, std::void_t<decltype(Problem::kName)>> : std::true_type {};

// How Main meets a problem. Every field has a default: a problem struct with a
// `static constexpr const char* kName` needs none of them.
template <typename Problem>
struct ProblemCli {
  std::string name;   // in saved models and messages (default: Problem::kName)
  std::string usage;  // the --help text (default: one line naming the problem)
  // Runs once the problem's declared and shared parameters are set, from the command line or a
  // saved model: checks across parameters, members derived from several; false with
  // "--flag: reason". Optional.
  std::function<bool(Problem*, std::string*)> build;
  // Names not of this problem that a model file may carry (older files recorded more). Optional.
  ToleratedParameter tolerate;
};

// A whole driver for Problem, as the paper's problems have. Its flags are the solver's, the shared
// problem flags and the problem's declared parameters (DeclareParameters, parameters.h), with
// Problem::DriverDefaults() where it has them:
//   - no --model: solve (Run): flags in, Solve, validation, the closed loop, --verify_starts,
//     summary.json and the CSVs under --output_dir, --save_model;
//   - --model=M --points=P [--out=O]: V, grad V and u of a saved model of this problem at each
//     state of P (EvaluateModel);
//   - --model=M --verify_starts=N: the saved model against trajectory optimisation at N starts
//     spread over its domain (ReportVerification);
//   - --model=M --x0=X [--mc_trajectories=K --horizon=T ...]: the saved model's closed loop
//     from X and K uniform starts, beside the limited LQR's (SimulateSavedModel);
//   - --model=M --export_c --output_dir=D [--prefix=P --input_matrix=auto]: the saved model as a
//     dependency-free C99 controller, D/P.h and D/P.c (ExportSavedModel), as xtfc_export writes.
// Returns the exit code (see ExitCode).
//
//   int main(int argc, char** argv) { return xtfc::cli::Main<MyProblem>(argc, argv); }
template <typename Problem>
int Main(int argc, char** argv, ProblemCli<Problem> cli = {}) {
  if constexpr (HasProblemName<Problem>::value) {
    if (cli.name.empty()) cli.name = Problem::kName;
  }
  // A programming error of the caller's main, not bad input.
  CHECK(!cli.name.empty()) << "xtfc::cli::Main: give the problem a static constexpr const char* "
                              "kName, or set ProblemCli::name";
  if (cli.usage.empty()) {
    cli.usage = "Learns the optimal feedback controller of the " + cli.name +
                " problem from the HJB equation with X-TFC and Ceres.\nUsage: " + argv[0] +
                " [flags] | --model=M --points=P [--out=O] | --model=M --verify_starts=N | "
                "--model=M --x0=X [--mc_trajectories=K] | --model=M --export_c --output_dir=D";
  }
  Problem problem;  // its defaults, then the command line's or the model file's parameters
  std::vector<std::string> parameters = SharedProblemParameters();
  {
    Problem defaults;
    const ParameterList declared = DeclaredParameters(&defaults);
    RegisterParameterFlags(declared);
    for (const Parameter& p : declared.parameters()) parameters.push_back(p.name);
    ApplyDriverDefaults(defaults);
    // A driver default may set a problem parameter that another default depends on (the
    // pendulum's limit, its lambda), so that --help shows what runs.
    std::string ignored;
    if (ApplyProblemFlags(&defaults, &ignored)) ApplyDriverDefaults(defaults);
  }
  Init(cli.usage.c_str(), &argc, &argv);
  const SavedModelFlags flags = GetSavedModelFlags();
  std::string error;
  if (flags.model.empty()) {
    if (!flags.points.empty() || !flags.out.empty()) {
      return Fail("--points/--out: evaluate a saved model, given with --model");
    }
    if (!RejectExportFlags(&error)) return Fail(error);
    if (!ProblemFromFlags(&problem, &error) || (cli.build && !cli.build(&problem, &error))) {
      return Fail(error);
    }
    ApplyDriverDefaults(problem);
    return Run(cli.name, problem);
  }
  // A saved model fixes its problem: a parameter given beside it would be silently replaced.
  for (const std::string& name : parameters) {
    if (FlagGiven(name)) {
      return Fail("--" + name + ": not with --model, whose problem parameters are used");
    }
  }
  if (!flags.save_model.empty()) {
    return Fail("--save_model: not with --model, which evaluates or verifies a saved model");
  }
  if (!RejectTrainingFlags(&error)) return Fail(error);
  if (flags.points.empty() && !flags.out.empty()) return Fail("--out: only with --points");
  SavedModel saved;
  if (!LoadModel(flags.model, &saved, &error)) return Fail("--model: " + error);
  if (saved.problem != cli.name) {
    return Fail("--model: a model of the " + saved.problem + " problem, not of " + cli.name);
  }
  if (!ProblemFromSavedModel(flags.model, saved, cli.tolerate, cli.build, &problem, &error)) {
    return Fail(error);
  }
  const std::string closed_loop = ClosedLoopFlagGiven();
  if (flags.export_c) {
    if (!flags.points.empty() || FlagGiven("verify_starts") || !closed_loop.empty()) {
      return Fail("--export_c: exports the model; evaluate (--points), verify (--verify_starts) "
                  "or simulate (--x0, --mc_trajectories) it in another run");
    }
    return ExportSavedModel(problem, saved, cli.name + " --export_c");
  }
  if (!RejectExportFlags(&error)) return Fail(error);
  if (!closed_loop.empty()) {
    if (!flags.points.empty() || FlagGiven("verify_starts")) {
      return Fail("--" + closed_loop + ": simulates the model's closed loop; evaluate (--points) "
                  "or verify (--verify_starts) it in another run");
    }
    return SimulateSavedModel(problem, saved, cli.name);
  }
  if (!flags.points.empty()) {
    if (FlagGiven("verify_starts")) {
      return Fail("--verify_starts: not with --points, which evaluates; verify in another run");
    }
    if (FlagGiven("output_dir")) {
      return Fail("--output_dir: not with --points, which writes to --out (or standard output)");
    }
    return EvaluateModel(problem, saved, flags.model, flags.points, flags.out);
  }
  VerificationOptions options;
  PointMatrix starts;
  if (!VerificationFromFlags(saved.domain_lower, saved.domain_upper, &options, &starts,
                             &error)) {
    return Fail(error);
  }
  if (starts.rows() == 0) {
    return Fail("--model: give --points, --verify_starts, --x0 (the closed loop) or --export_c");
  }
  if (!BasisFitFromFlags(starts.rows(), &error)) return Fail(error);
  if (!PrepareOutputs(&error)) return Fail(error);
  WarnOutsideTrainingBox(saved, starts);
  const VerificationReport report = Verify(problem, saved.model, starts, options);
  return ReportVerification(cli.name, report, options, Problem::kNumStates, &saved);
}

}  // namespace xtfc::cli

#endif  // XTFC_CLI_H_
