#include "xtfc/cli.h"

#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <map>
#include <optional>
#include <sstream>

#include "ceres/types.h"
#include "gflags/gflags.h"
#include "glog/logging.h"
#include "nlohmann/json.hpp"

namespace {
// The flags' defaults are the library's: one source of truth.
const xtfc::SolverOptions kDefaults;
}  // namespace

// The value model.
DEFINE_string(basis, xtfc::BasisToString(kDefaults.model.basis),
              "The basis of V: neurons (random swish-family features, the paper) or spline "
              "(tensor cubic B-splines on a grid over the training box, up to 4 states; README, "
              "\"The spline basis\").");
DEFINE_double(spline_spacing, kDefaults.model.spline_spacing,
              "--basis=spline: cell width per state relative to the domain's half width; 0: "
              "from the number of states (0.025 at 2, 0.1 at 3).");
DEFINE_int32(spline_points_per_cell, kDefaults.spline_points_per_cell,
             "--basis=spline: collocation points in each cell of the grid, on top of "
             "--num_points.");
DEFINE_double(spline_weight_exponent, kDefaults.spline_weight_exponent,
              "--basis=spline: residuals weighted by (mean r / r(x))^e; this is e, 0: from the "
              "number of states (1 up to 2, 2 above).");
DEFINE_int32(num_hidden, kDefaults.model.num_hidden,
             "Hidden neurons N of the ELM; 0: from the number of states (100 up to 2, 1000 "
             "from 6).");
DEFINE_string(activation, xtfc::ActivationToString(kDefaults.model.activation), "Activation: swish (z sigmoid(s z)) or tanh (tanh(s z)).");
DEFINE_double(slope, kDefaults.model.slope, "Activation slope s.");
DEFINE_double(weight_scale, kDefaults.model.weight_scale,
              "Input weights ~ U(-a, a) / half width of the domain per state; this is a. 0: "
              "from the number of states (0.5 up to 3, 1/32 from 6).");
DEFINE_double(bias_scale, kDefaults.model.bias_scale, "Biases ~ U(-b, b); this is b.");
DEFINE_string(origin_constraint,
              xtfc::OriginConstraintToString(kDefaults.model.origin_constraint),
              "value (V(0) = 0, the paper) or value_and_gradient (also grad V(0) = 0).");
DEFINE_uint64(seed, 1, "Seed of every random draw: weights, biases, collocation and "
                       "validation points.");
// Collocation.
DEFINE_int32(num_points, kDefaults.num_points,
             "Collocation points M; 0: from the number of states (400 up to 2, 10 N above).");
DEFINE_string(sampling, xtfc::SamplingToString(kDefaults.sampling), "Collocation points: uniform, sobol, halton or grid.");
// Step 1.
DEFINE_string(warm_start, xtfc::WarmStartToString(kDefaults.warm_start), "ELM warm start target: none, quadratic (x^T Q x) or lqr "
                                 "(x^T P x of the linearisation).");
DEFINE_double(warm_start_regularization, kDefaults.warm_start_regularization, "Tikhonov weight of the warm-start fit.");
DEFINE_int32(policy_iterations, kDefaults.policy_iterations, "Policy-iteration steps (linear solves) before Ceres.");
// Step 2.
DEFINE_double(regularization, kDefaults.regularization, "lambda of the paper's loss: lambda ||beta||^2.");
DEFINE_double(residual_tolerance, kDefaults.residual_tolerance,
              "Stop the refinement once the RMS HJB residual is at most this times the RMS of "
              "r(x) over the points (0: off).");
DEFINE_double(stall_tolerance, kDefaults.stall_tolerance,
              "Stop the refinement (converged) once the cost fell by less than this, relative, "
              "over the last five accepted steps (0: off).");
DEFINE_string(jacobian, xtfc::JacobianTypeToString(kDefaults.jacobian), "Residual Jacobian: structured (envelope theorem) or "
                                      "autodiff (DynamicAutoDiffCostFunction).");
DEFINE_string(residual_weighting, xtfc::ResidualWeightingToString(kDefaults.residual_weighting),
              "Collocation residual weights: uniform (the paper's mean square) or relative (each "
              "point's residual relative to its running cost r(x), floored at 1% of r's mean).");
DEFINE_bool(whiten, kDefaults.whiten, "Refine in whitened coordinates beta = S^-1 R^-1 gamma "
                                     "(false: refine beta; then use --linear_solver=dense_qr).");
DEFINE_double(whitening_floor, kDefaults.whitening_floor,
              "With --linear_solver=cgnr, the damping floor of the whitening relative to unit "
              "columns, in [0, 1): Jacobian directions below sqrt of it are damped in gamma "
              "(0: the policy-iteration floor, --damping_floor). Direct solvers ignore it.");
DEFINE_double(damping_floor, kDefaults.damping_floor,
              "Damping of the policy-iteration steps and the whitening relative to unit columns, "
              "in [0, 1) (the refinement's LM damping is --min_lm_diagonal/--max_lm_diagonal).");
DEFINE_string(minimizer, "trust_region", "Ceres minimizer: trust_region or line_search.");
DEFINE_string(trust_region_strategy, "levenberg_marquardt",
              "Ceres trust region strategy: levenberg_marquardt or dogleg.");
DEFINE_string(dogleg, "traditional_dogleg", "Ceres dogleg type: traditional_dogleg or "
                                            "subspace_dogleg.");
DEFINE_string(linear_solver, "dense_normal_cholesky",
              "Ceres linear solver: dense_qr, dense_normal_cholesky, sparse_normal_cholesky, "
              "cgnr, iterative_schur, sparse_schur, dense_schur.");
DEFINE_string(dense_linear_algebra_library, "eigen", "Ceres dense linear algebra: eigen or lapack.");
DEFINE_int32(cgnr_from_neurons, kDefaults.cgnr_from_neurons,
             "From this many neurons on, refine by cgnr where --linear_solver is "
             "dense_normal_cholesky (0: never).");
DEFINE_string(preconditioner, "identity", "Ceres preconditioner of cgnr: identity or jacobi.");
DEFINE_double(eta, kDefaults.ceres.eta, "Ceres forcing sequence of the iterative linear solver "
                                        "(its relative model-decrease tolerance).");
DEFINE_int32(max_linear_solver_iterations, kDefaults.ceres.max_linear_solver_iterations,
             "Ceres iteration limit of the iterative linear solver.");
DEFINE_string(line_search_direction, "lbfgs",
              "Ceres line search direction: lbfgs, bfgs, nonlinear_conjugate_gradient or "
              "steepest_descent.");
DEFINE_string(line_search, "wolfe", "Ceres line search type: wolfe or armijo.");
DEFINE_int32(max_lbfgs_rank, kDefaults.ceres.max_lbfgs_rank, "Ceres L-BFGS memory.");
DEFINE_int32(max_num_iterations, kDefaults.ceres.max_num_iterations, "Ceres iteration limit (0: warm start only).");
DEFINE_double(function_tolerance, kDefaults.ceres.function_tolerance, "Ceres relative cost-change tolerance.");
DEFINE_double(gradient_tolerance, kDefaults.ceres.gradient_tolerance, "Ceres gradient tolerance.");
DEFINE_double(parameter_tolerance, kDefaults.ceres.parameter_tolerance, "Ceres relative step tolerance.");
DEFINE_double(initial_trust_region_radius, kDefaults.ceres.initial_trust_region_radius, "Ceres initial trust region radius.");
DEFINE_double(min_lm_diagonal, kDefaults.ceres.min_lm_diagonal,
              "Ceres lower clamp of the LM/dogleg diagonal regulariser.");
DEFINE_double(max_lm_diagonal, kDefaults.ceres.max_lm_diagonal,
              "Ceres upper clamp of the LM/dogleg diagonal regulariser.");
DEFINE_int32(num_threads, kDefaults.ceres.num_threads, "Ceres threads for residual and Jacobian evaluation.");
DEFINE_bool(progress, false, "Print Ceres' per-iteration progress (also with --v=1).");
// The problem.
DEFINE_string(domain_lower, "", "Training box lower corner, n comma-separated values "
                                "(default: the problem's).");
DEFINE_string(domain_upper, "", "Training box upper corner (default: the problem's).");
DEFINE_string(control_weight, "", "R, m*m comma-separated values row-major (default: the "
                                  "problem's).");
DEFINE_string(control_limit, "", "Control limit: none, clip or tanh (default: clip when "
                                 "--u_max or --u_min is given, else none).");
DEFINE_string(u_min, "", "Lower control limits, m values or one for all (default: -u_max).");
DEFINE_string(u_max, "", "Upper control limits, m values or one for all.");
// Closed loop.
DEFINE_string(x0, "", "Closed-loop start, n comma-separated values (default: 0.9 times the "
                      "domain's upper corner).");
DEFINE_int32(mc_trajectories, 20, "Monte Carlo closed-loop starts, uniform in the domain.");
DEFINE_double(horizon, 10.0,
              "Simulated time [s]; 0: 20 time constants of the LQR closed loop (its slowest "
              "mode), the rollouts' horizon.");
DEFINE_double(output_step, 0.0, "Sampling step of trajectories.csv [s] (0: horizon / 200).");
DEFINE_double(ode_abs_tolerance, 1e-6, "Dormand-Prince absolute error tolerance.");
DEFINE_double(ode_rel_tolerance, 1e-6, "Dormand-Prince relative error tolerance.");
DEFINE_double(convergence_tolerance, 1e-3, "A trajectory has converged when |x(horizon)| is "
                                           "at most this.");
// The training region.
DEFINE_string(training_region, xtfc::TrainingRegionToString(kDefaults.region.type),
              "Where the HJB is enforced: domain (the box), or trajectories (the box and the "
              "states its learned closed loops visit outside it).");
DEFINE_int32(region_rounds, kDefaults.region.rounds,
             "Solves in all with --training_region=trajectories: the domain, then each with the "
             "last closed loop's states outside the region added.");
DEFINE_int32(region_starts, kDefaults.region.starts,
             "Closed-loop starts on the domain's boundary for the region (0: the 2^n corners "
             "and 16 per state).");
DEFINE_double(region_point_share, kDefaults.region.point_share,
              "Collocation points added around those states, as a share of --num_points.");
DEFINE_bool(region_lqr_runs, kDefaults.region.lqr_runs,
            "The limited LQR controller's closed loops from the same starts add the states "
            "they visit outside the region too, where they come home at a cost within "
            "--region_lqr_run_gap of V(x0).");
DEFINE_double(region_lqr_run_gap, kDefaults.region.lqr_run_gap,
              "With --region_lqr_runs: the largest relative excess of an LQR run's realised cost "
              "over V(x0) at which its states count.");
// Step 3, the rollout fit.
DEFINE_int32(rollout_starts, kDefaults.rollouts.starts,
             "Closed-loop starts spread over the domain whose realised cost-to-go V is also "
             "fitted to, next to the HJB (0: off).");
DEFINE_int32(rollout_rounds, kDefaults.rollouts.rounds,
             "Rollout fits in all; each is kept only if V and its closed loop agree better.");
DEFINE_double(rollout_weight, kDefaults.rollouts.weight,
              "Weight of the rollout values' relative errors against the HJB residual.");
DEFINE_int32(rollout_intervals, kDefaults.rollouts.intervals,
             "RK4 intervals of each rollout over 20 LQR time constants (each cut in two).");
DEFINE_int32(region_threads, kDefaults.region.num_threads,
             "Threads for the training region's closed-loop runs (results do not depend on it).");
DEFINE_double(rollout_tolerance, kDefaults.rollouts.tolerance,
              "No rollout fit while V agrees with its closed loop's realised cost to this, "
              "relative, at the worst start and to a tenth of it at the median (0: always fit).");
DEFINE_int32(rollout_threads, kDefaults.rollouts.num_threads,
             "Threads for the rollouts (results do not depend on it).");
// Verification against trajectory optimisation.
DEFINE_int32(verify_starts, 0, "Starts spread over the domain, corners first, at which V and the "
                               "closed loop are checked against trajectory optimisation (0: off).");
DEFINE_int32(verify_threads, 2, "Threads for --verify_starts (results do not depend on it).");
DEFINE_bool(verify_learned_guess, xtfc::VerificationOptions().learned_guess,
            "Verification (--verify_starts, xtfc_verify): run the optimiser again from the "
            "learned closed loop at every start and keep the lower optimum (false: only where "
            "that loop costs less than J_opt: about half the verifier's time).");
DEFINE_int32(verify_neighbours, xtfc::VerificationOptions().neighbours,
             "Verification (--verify_starts, xtfc_verify): after the first pass, solve each "
             "start again from the optimal trajectories of its N nearest starts, in up to three "
             "passes, and keep the lowest optimum (0: off; up to N solves per start and pass).");
DEFINE_double(verify_tolerance, xtfc::TrajectoryOptimizerOptions().tolerance,
              "Relative change of the optimal cost at which the verifier's mesh refinement and "
              "horizon doubling stop.");
DEFINE_bool(basis_fit, false,
            "With verification (--verify_starts, or xtfc_verify): refit the model's own features "
            "to J_opt at the verified starts, a seeded quarter held out, and print the held-out "
            "error beside the model's: whether the basis or the training limits V "
            "(verification.h, FitBasisToOptimum).");
DEFINE_string(basis_sizes, "",
              "With --basis_fit: also refit fresh bases of these sizes (comma-separated neuron "
              "counts), drawn as the model's features were, on the same held-out split: how "
              "large a basis V needs (verification.h, BasisFitOptions::sizes).");
// Verdicts.
DEFINE_double(fit_tolerance, 1e-2, "Loose fit (exit 4) above this rms HJB residual relative to "
                                   "the rms running cost on the validation points.");
DEFINE_double(cost_gap_tolerance, 1e-2,
              "Closed loop contradicts V (exit 5) when the median |J - V| / V over the closed-loop "
              "starts (and the verified starts) is above this.");
// Outputs.
DEFINE_string(model, "", "A saved model (a driver's --save_model): with --points, evaluate it; with "
              "--verify_starts, verify it (drivers; xtfc_eval, xtfc_verify, xtfc_export).");
DEFINE_string(points, "", "With --model: CSV file of states to evaluate, one per row (header optional).");
DEFINE_string(out, "", "With --model and --points: output CSV (default: standard output).");
DEFINE_string(output_dir, "", "Directory for summary.json, loss_history.csv, value_grid.csv, "
                              "trajectories.csv.");
DEFINE_string(save_model, "", "Path of the trained model (JSON) for xtfc_eval.");
DEFINE_bool(export_c, false, "With --model and --output_dir: write the model as a dependency-free "
                             "C99 controller, <prefix>.h and <prefix>.c (as xtfc_export does).");
DEFINE_string(prefix, "xtfc", "Of an export: prefix of the C names and of the two files (a C "
                              "identifier).");
DEFINE_string(input_matrix, "auto",
              "Of an export: auto (fold B in where it is constant over the training box, else a "
              "hook), constant (fold it in; an error where it is not constant) or hook (the user "
              "supplies <prefix>_input_matrix).");

namespace xtfc::cli {
namespace {

std::string BadChoice(const char* flag, const std::string& value, const char* choices) {
  return std::string("--") + flag + ": unknown value '" + value + "' (choices: " + choices + ")";
}

namespace fs = std::filesystem;

// Every file a driver or tool may write into --output_dir.
constexpr const char* kOutputNames[] = {"summary.json",     "loss_history.csv",
                                        "value_grid.csv",   "trajectories.csv",
                                        "verification.csv", "verification.json",
                                        "closed_loop.json"};

// Leftovers are named "<prefix><pid>" or "<prefix>...-<pid>": those of processes that are gone
// (a run killed while writing) are removed by the next writer to the same place.
bool LeftoverOfGoneProcess(const std::string& name, const std::string& prefix) {
  if (name.compare(0, prefix.size(), prefix) != 0) return false;
  const size_t digits = name.find_last_not_of("0123456789");
  if (digits == name.size() - 1 || digits + 1 < prefix.size()) return false;
  long pid = 0;
  const char* first = name.data() + digits + 1;
  if (std::from_chars(first, name.data() + name.size(), pid).ec != std::errc() || pid <= 0 ||
      pid == getpid()) {
    return false;
  }
  return kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH;
}

void RemoveLeftovers(const fs::path& directory, const std::string& prefix,
                     const fs::path& keep = {}) {
  std::error_code code;
  for (fs::directory_iterator it(directory, code), end; !code && it != end; it.increment(code)) {
    if (it->path().filename() != keep &&
        LeftoverOfGoneProcess(it->path().filename().string(), prefix)) {
      std::error_code ignored;
      fs::remove_all(it->path(), ignored);
    }
  }
}

bool WriteText(const fs::path& path, const std::string& text, std::string* error) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) {
    *error = "cannot write " + path.string() + ": " + std::strerror(errno);
    std::error_code ignored;
    fs::remove(path, ignored);
    return false;
  }
  return true;
}

std::string TemporaryName(const std::string& path) {
  return path + ".tmp." + std::to_string(getpid());
}

// Writes every file or none: temporaries first, then renames. The directories are created here,
// when there is something to write, so that a run that fails leaves no empty output directory.
bool WriteAll(const std::vector<std::pair<std::string, std::string>>& files, std::string* error) {
  std::vector<std::string> temporaries;
  const auto remove_temporaries = [&temporaries](size_t from) {
    for (size_t k = from; k < temporaries.size(); ++k) std::remove(temporaries[k].c_str());
  };
  for (const auto& [path, text] : files) {
    const fs::path parent = fs::path(path).parent_path();
    std::error_code code;
    if (!parent.empty()) fs::create_directories(parent, code);
    if (!parent.empty() && !fs::is_directory(parent, code)) {
      remove_temporaries(0);
      *error = "cannot create the directory " + parent.string() +
               (code ? ": " + code.message() : std::string());
      return false;
    }
    RemoveLeftovers(parent.empty() ? fs::path(".") : parent,
                    fs::path(path).filename().string() + ".tmp.");
    temporaries.push_back(TemporaryName(path));
    if (!WriteText(temporaries.back(), text, error)) {
      temporaries.pop_back();
      remove_temporaries(0);
      return false;
    }
  }
  for (size_t i = 0; i < files.size(); ++i) {
    if (std::rename(temporaries[i].c_str(), files[i].first.c_str()) != 0) {
      *error = "cannot rename " + temporaries[i] + ": " + std::strerror(errno);
      remove_temporaries(i);
      return false;
    }
  }
  return true;
}

// Replaces whatever is at `at` by a symbolic link to `target`, in one rename; the link is made
// in the store first, so that a kill leaves nothing in the user's part of the directory.
bool ReplaceBySymlink(const fs::path& target, const fs::path& at, const fs::path& store,
                      std::string* error) {
  const fs::path temporary =
      store / ("tmp-" + at.filename().string() + "-" + std::to_string(getpid()));
  std::error_code code;
  fs::remove(temporary, code);
  fs::create_symlink(target, temporary, code);
  if (!code) fs::rename(temporary, at, code);
  if (code) {
    std::error_code ignored;
    fs::remove(temporary, ignored);
    *error = "cannot link " + at.string() + ": " + code.message();
    return false;
  }
  return true;
}

}  // namespace

bool PublishOutputSet(const std::string& directory,
                      const std::vector<std::pair<std::string, std::string>>& files,
                      std::string* error) {
  const fs::path root = directory;
  const fs::path store = root / kOutputStore;
  const fs::path current = store / "current";
  std::error_code code;
  fs::create_directories(store, code);
  if (!fs::is_directory(store, code)) {
    *error = "cannot create the directory " + store.string() +
             (code ? ": " + code.message() : std::string());
    return false;
  }
  // The set published now, if any; its run is never a leftover, whether or not its process
  // still runs.
  fs::path previous = fs::read_symlink(current, code);
  if (code) previous.clear();
  RemoveLeftovers(store, "run-", previous);
  RemoveLeftovers(store, "tmp-");
  const auto link_target = [](const std::string& name) {
    return fs::path(kOutputStore) / "current" / name;
  };
  const auto now = std::chrono::system_clock::now().time_since_epoch();
  const std::string run =
      "run-" + std::to_string(std::chrono::duration_cast<std::chrono::nanoseconds>(now).count()) +
      "-" + std::to_string(getpid());
  const fs::path staged = store / run;
  const auto fail = [&](const std::string& message) {
    std::error_code ignored;
    fs::remove_all(staged, ignored);
    *error = message;
    return false;
  };
  if (!fs::create_directory(staged, code)) {
    return fail("cannot create the directory " + staged.string() + ": " + code.message());
  }
  for (const auto& [name, text] : files) {
    CHECK(!name.empty() && name.find('/') == std::string::npos && name != kOutputStore) << name;
    if (!WriteText(staged / name, text, error)) return fail(*error);
  }

  // Every name that gets a link: this set's, and those of an adopted set.
  std::vector<std::string> names;
  for (const auto& file : files) names.push_back(file.first);

  // A directory written before output sets were published this way holds plain files (outputs,
  // and a model of the same name as this one's): they are adopted as the previous set first
  // (hard links, so nothing a reader sees changes), so that replacing each by its link below
  // changes nothing either.
  if (previous.empty()) {
    const std::string adopted = "run-0-" + std::to_string(getpid());
    fs::create_directory(store / adopted, code);
    std::vector<std::string> candidates(std::begin(kOutputNames), std::end(kOutputNames));
    candidates.insert(candidates.end(), names.begin(), names.end());
    for (const std::string& name : candidates) {
      const fs::path file = root / name, kept = store / adopted / name;
      if (!fs::is_regular_file(fs::symlink_status(file, code)) || fs::exists(kept, code)) continue;
      fs::create_hard_link(file, kept, code);
      if (code) fs::copy_file(file, kept, code);
      if (code) return fail("cannot keep " + file.string() + ": " + code.message());
    }
    if (!ReplaceBySymlink(adopted, current, store, error)) return fail(*error);
    previous = adopted;
  }
  // The previous set's names get their links too: a run killed while replacing adopted plain
  // files by links left some of them plain.
  std::vector<std::string> previous_names;
  for (fs::directory_iterator it(store / previous, code), end; !code && it != end;
       it.increment(code)) {
    previous_names.push_back(it->path().filename().string());
    const std::string& name = previous_names.back();
    if (std::find(names.begin(), names.end(), name) == names.end()) names.push_back(name);
  }

  // Each output is a link through "current": made once, then every later set is published by
  // swapping that one link.
  for (const std::string& name : names) {
    const fs::path link = root / name;
    const fs::path target = link_target(name);
    if (fs::is_symlink(fs::symlink_status(link, code)) && fs::read_symlink(link, code) == target) {
      continue;
    }
    if (fs::is_directory(fs::symlink_status(link, code))) {
      return fail(link.string() + " is a directory");
    }
    if (!ReplaceBySymlink(target, link, store, error)) return fail(*error);
  }
  // The one step: after it every link reads this run's file, before it the previous run's.
  if (!ReplaceBySymlink(run, current, store, error)) return fail(*error);

  // Tidying: a kill from here on leaves at most the previous set's directory, which the next
  // run removes. The previous set's outputs that this run did not write now read nothing; their
  // links go.
  for (const std::string& name : previous_names) {
    const bool written = std::any_of(files.begin(), files.end(),
                                     [&name](const auto& file) { return file.first == name; });
    std::error_code ignored;
    if (!written && fs::read_symlink(root / name, ignored) == link_target(name)) {
      fs::remove(root / name, ignored);
    }
  }
  std::error_code ignored;
  fs::remove_all(store / previous, ignored);
  return true;
}

namespace {

nlohmann::json NumberOrNull(bool known, double value) {
  if (!known || !std::isfinite(value)) return nullptr;
  return value;
}

nlohmann::json VectorJson(const Eigen::VectorXd& v) {
  nlohmann::json out = nlohmann::json::array();
  for (int i = 0; i < v.size(); ++i) out.push_back(v[i]);
  return out;
}

// The flags of this file (the solver's and the shared problem flags), not the problem's
// parameters, gflags', glog's or anything else the program links. gflags records the __FILE__ of
// each definition, which for this file's flags is this __FILE__.
std::vector<gflags::CommandLineFlagInfo> OwnFlags() {
  std::vector<gflags::CommandLineFlagInfo> flags, own;
  gflags::GetAllFlags(&flags);
  for (const auto& flag : flags) {
    if (flag.filename == __FILE__) own.push_back(flag);
  }
  return own;
}

// How the model was trained: this file's flags but the problem's (SharedProblemParameters).
std::map<std::string, std::string> TrainingSettings() {
  const std::vector<std::string> shared = SharedProblemParameters();
  std::map<std::string, std::string> values;
  for (const auto& flag : OwnFlags()) {
    if (std::find(shared.begin(), shared.end(), flag.name) == shared.end()) {
      values[flag.name] = flag.current_value;
    }
  }
  return values;
}

// The solver and shared problem flags as run (the problem itself: problem_parameters).
nlohmann::json Settings() {
  nlohmann::json settings = nlohmann::json::object();
  for (const auto& flag : OwnFlags()) {
    if (flag.type == "bool") {
      settings[flag.name] = flag.current_value == "true";
    } else if (flag.type == "string") {
      settings[flag.name] = flag.current_value;
    } else if (flag.type == "double") {
      settings[flag.name] = std::stod(flag.current_value);
    } else if (flag.type == "uint64") {
      settings[flag.name] = std::stoull(flag.current_value);
    } else {
      settings[flag.name] = std::stoll(flag.current_value);
    }
  }
  return settings;
}

nlohmann::json ClosedLoopJson(const ClosedLoopReport& c, const SimulationOptions& simulation) {
  return {{"trajectories", c.trajectories},
          {"horizon", simulation.horizon},
          {"convergence_tolerance", simulation.convergence_tolerance},
          {"converged_fraction", c.converged_fraction},
          {"max_final_state_norm", NumberOrNull(true, c.max_final_state_norm)},
          {"max_control_violation", c.max_control_violation},
          {"median_cost_gap", NumberOrNull(true, c.median_cost_gap)},
          {"mean_cost_ratio_vs_lqr", NumberOrNull(true, c.mean_cost_ratio_vs_lqr)},
          {"lqr_converged_fraction", NumberOrNull(true, c.lqr_converged_fraction)},
          {"worse_than_lqr", c.worse_than_lqr},
          {"max_excess_over_lqr", NumberOrNull(true, c.max_excess_over_lqr)},
          {"step_capped", c.step_capped}};
}

// What the closed loop from the starts says against V and the limited LQR: one message per
// contradiction (exit kClosedLoopContradicts).
std::vector<std::string> ClosedLoopVerdicts(const ClosedLoopReport& c) {
  std::vector<std::string> messages;
  std::ostringstream out;
  out << std::setprecision(3);
  if (c.trajectories > 0 && !(c.median_cost_gap <= FLAGS_cost_gap_tolerance)) {
    out << "the closed loop contradicts V: median |J - V| / V = " << c.median_cost_gap << " over "
        << c.trajectories << " starts (--cost_gap_tolerance=" << FLAGS_cost_gap_tolerance << ")";
    messages.push_back(out.str());
    out.str("");
  }
  if (c.worse_than_lqr > 0) {
    out << "the learned closed loop does worse than the limited LQR controller from "
        << c.worse_than_lqr << " of " << c.trajectories << " starts";
    if (c.max_excess_over_lqr > 0) out << ", by at most " << c.max_excess_over_lqr << " of J_lqr";
    messages.push_back(out.str());
  }
  return messages;
}

// What the run's own checks say of the result, most severe first (driver.h's exit codes).
struct Verdict {
  int code = kSuccess;
  std::vector<std::string> messages;
  double fit_ratio = 0;  // rms HJB residual / rms r(x) on the validation points
};

// More closed-loop runs than anyone reads; also keeps 1 + count and the sample buffers in range.
constexpr int kMaxTrajectories = 1000000;
// Closed-loop samples kept in memory and written to trajectories.csv, over all runs.
constexpr double kMaxRecordedSamples = 1e7;

// V's rounding bound, relative to max |V|, above which a driver warns.
constexpr double kRoundingWarning = 1e-6;

Verdict Judge(const RunRecord& r) {
  Verdict v;
  std::ostringstream out;
  out << std::setprecision(3);
  auto add = [&](int code, const std::string& message) {
    v.messages.push_back(message);
    // 3 (a wrong branch) outranks 5 (a controller that contradicts V), which outranks 4.
    auto rank = [](int c) { return c == kNotStabilising ? 3 : c == kClosedLoopContradicts ? 2 : 1; };
    if (v.code == kSuccess || rank(code) > rank(v.code)) v.code = code;
  };
  auto text = [&](auto&&... parts) {
    out.str("");
    (out << ... << parts);
    return out.str();
  };
  if (!r.assessment.stability.stabilising) {
    add(kNotStabilising, "not the stabilising solution of the HJB: " + r.assessment.stability.message);
  }
  for (const std::string& message : ClosedLoopVerdicts(r.assessment.closed_loop.report)) {
    add(kClosedLoopContradicts, message);
  }
  const VerificationSummary& f = r.assessment.verification.summary;
  if (f.starts > 0) {
    if (f.verified > 0 && !(f.median_value_error <= FLAGS_cost_gap_tolerance)) {
      add(kClosedLoopContradicts,
          text("V is off the trajectory optimum: median |V - J_opt| / J_opt = ",
               f.median_value_error, " over ", f.verified, " verified starts"));
    }
    if (f.learned_worse_than_lqr > 0) {
      add(kClosedLoopContradicts,
          text("against trajectory optimisation, the learned closed loop does worse than the "
               "limited LQR controller from ", f.learned_worse_than_lqr, " of ", f.verified,
               " starts"));
    }
  }
  v.fit_ratio = r.assessment.validation.rms_residual / std::max(r.assessment.state_cost_rms, 1e-300);
  if (!(v.fit_ratio <= FLAGS_fit_tolerance)) {
    add(kLooseFit, text("loose fit: the rms HJB residual is ", v.fit_ratio,
                        " of the rms running cost on the validation points (--fit_tolerance=",
                        FLAGS_fit_tolerance, ")"));
  }
  // Out of iterations while the cost still fell: at a floor (the last two iterations gained
  // less than --stall_tolerance) the iterations were idle, not short.
  const std::vector<ceres::IterationSummary>& h = r.summary.ceres.iterations;
  const bool still_falling =
      h.size() < 3 || h[h.size() - 3].cost - h.back().cost > FLAGS_stall_tolerance * h[h.size() - 3].cost;
  if (r.summary.outcome == SolveOutcome::kNotConverged &&
      still_falling) {
    add(kLooseFit, text("the refinement did not converge in ", r.summary.iterations,
                        " iterations (cost ", r.summary.initial_cost, " -> ",
                        r.summary.final_cost, "; raise --max_num_iterations)"));
  }
  return v;
}

namespace {

// --basis_sizes: comma-separated neuron counts in [1, kMaxBasisSize]; none when empty.
bool BasisSizesFromFlags(std::vector<int>* sizes, std::string* error) {
  sizes->clear();
  if (FLAGS_basis_sizes.empty()) return true;
  std::vector<double> values;
  std::string reason;
  if (!ParseList(FLAGS_basis_sizes, &values, &reason)) {
    *error = "--basis_sizes: " + reason;
    return false;
  }
  for (double v : values) {
    if (!(v >= 1 && v <= kMaxBasisSize && v == std::floor(v))) {
      *error = "--basis_sizes: each must be a whole number of neurons in [1, " +
               std::to_string(kMaxBasisSize) + "], got " + FormatNumber(v);
      return false;
    }
    sizes->push_back(static_cast<int>(v));
  }
  return true;
}

std::string BasisFitText(const BasisFitReport& fit) {
  std::ostringstream out;
  out << std::setprecision(3);
  if (!fit.success) return "basis fit            none: " + fit.message + "\n";
  const BasisRefit& own = fit.refit;
  out << "basis fit            the model's features refitted to J_opt at " << fit.fitted
      << " starts, " << fit.held_out << " held out (damping " << own.damping
      << ", by leave-one-out)\n"
      << "  refit, fitted      median " << own.fitted_median << ", max " << own.fitted_max << "\n"
      << "  refit, held out    median " << own.held_out_median << ", max " << own.held_out_max
      << "\n"
      << "  model, held out    median " << fit.model_median << ", max " << fit.model_max << "\n";
  for (const BasisRefit& size : fit.sizes) {
    std::ostringstream label;
    label << "  " << size.num_hidden << " fresh";
    out << std::left << std::setw(21) << label.str() << std::right;
    if (!size.success) {
      out << "none: " << size.message << "\n";
      continue;
    }
    out << "held out median " << size.held_out_median << ", max " << size.held_out_max
        << " (fitted " << size.fitted_median << " / " << size.fitted_max << ", damping "
        << size.damping << ")";
    // More neurons than fitted starts interpolate them: the held-out error is then the data's
    // limit, not the basis'.
    if (size.num_hidden > fit.fitted) out << "; more neurons than fitted starts";
    out << "\n";
  }
  return out.str();
}

nlohmann::json BasisRefitJson(const BasisRefit& refit) {
  if (!refit.success) return {{"num_hidden", refit.num_hidden}, {"message", refit.message}};
  return {{"num_hidden", refit.num_hidden},
          {"damping", refit.damping},
          {"fitted_median", refit.fitted_median},
          {"fitted_max", refit.fitted_max},
          {"held_out_median", refit.held_out_median},
          {"held_out_max", refit.held_out_max}};
}

nlohmann::json BasisFitJson(const BasisFitReport& fit) {
  if (!fit.success) return {{"message", fit.message}};
  // The model's own refit at the top level, as before fresh bases existed.
  nlohmann::json j = BasisRefitJson(fit.refit);
  j["fitted"] = fit.fitted;
  j["held_out"] = fit.held_out;
  j["model_median"] = fit.model_median;
  j["model_max"] = fit.model_max;
  if (!fit.sizes.empty()) {
    nlohmann::json sizes = nlohmann::json::array();
    for (const BasisRefit& size : fit.sizes) sizes.push_back(BasisRefitJson(size));
    j["sizes"] = sizes;
  }
  return j;
}

}  // namespace

nlohmann::json VerificationJson(const VerificationReport& report,
                                const VerificationOptions& options) {
  const VerificationSummary& f = report.summary;
  return {{"starts", f.starts},
          {"verified", f.verified},
          {"optimizer_failures", f.optimizer_failures},
          {"reoptimized", f.reoptimized},
          {"continued", f.continued},
          {"two_optima", f.two_optima},
          {"median_value_error", NumberOrNull(true, f.median_value_error)},
          {"max_value_error", NumberOrNull(true, f.max_value_error)},
          {"median_learned_gap", NumberOrNull(true, f.median_learned_gap)},
          {"max_learned_gap", NumberOrNull(true, f.max_learned_gap)},
          {"median_lqr_gap", NumberOrNull(true, f.median_lqr_gap)},
          {"max_lqr_gap", NumberOrNull(true, f.max_lqr_gap)},
          {"learned_worse_than_lqr", f.learned_worse_than_lqr},
          {"max_excess_over_lqr", NumberOrNull(true, f.max_excess_over_lqr)},
          {"worst_value_start", f.worst_value_start},
          {"worst_excess_start", f.worst_excess_start},
          {"learned_not_converged", f.learned_not_converged},
          {"max_j_opt_error", NumberOrNull(true, f.max_j_opt_error)},
          {"tolerance", options.optimizer.tolerance},
          {"learned_guess", options.learned_guess},
          {"neighbours", options.neighbours},
          {"seconds", f.seconds}};
}

nlohmann::json RegionJson(const RunRecord& r) {
  const SolverSummary& s = r.summary;
  return {{"type", TrainingRegionToString(r.options.region.type)},
          {"lower", VectorJson(s.training_lower)},
          {"upper", VectorJson(s.training_upper)},
          {"rounds", s.region_rounds},
          {"trajectory_points", s.region_points},
          {"closed_loop_runs", s.region_trajectories},
          {"closed_loop_states_outside", s.region_states_outside},
          {"closed_loop_diverged", s.region_diverged},
          {"closed_loop_unsettled", s.region_unsettled},
          {"closed_loop_median_gap", NumberOrNull(true, s.region_median_gap)},
          {"closed_loop_max_gap", NumberOrNull(true, s.region_max_gap)},
          {"seconds", s.region_seconds},
          {"note", s.region_note}};
}

nlohmann::json RolloutJson(const SolverSummary& s) {
  return {{"fits", s.rollout_fits},
          {"points", s.rollout_points},
          {"runs", s.rollout_trajectories},
          {"unsettled", s.rollout_unsettled},
          {"initial_median_gap", s.rollout_initial_median_gap},
          {"initial_max_gap", s.rollout_initial_max_gap},
          {"median_gap", s.rollout_median_gap},
          {"max_gap", s.rollout_max_gap},
          {"seconds", s.rollout_seconds},
          {"note", s.rollout_note}};
}


std::string SummaryJson(const RunRecord& r) {
  const SolverSummary& s = r.summary;
  const ValidationReport& v = r.assessment.validation;
  nlohmann::json j;
  j["problem"] = r.problem;
  j["num_states"] = r.num_states;
  j["num_controls"] = r.num_controls;
  j["settings"] = Settings();
  j["problem_parameters"] = r.parameters;
  j["timing_s"] = {{"warm_start", s.warm_start_seconds},
                   {"policy_iteration", s.policy_iteration_seconds},
                   {"refine", s.refine_seconds},
                   {"total", s.total_seconds}};
  const bool ran_ceres = s.refined;
  j["solver"] = {
      {"warm_start_cost", s.warm_start_cost},
      {"warm_start_fit_rms", s.warm_start_fit_rms},
      {"initial_cost", s.initial_cost},
      {"final_cost", s.final_cost},
      {"iterations", s.iterations},
      {"policy_iterations", s.policy_iterations},
      {"termination", ran_ceres ? Lower(ceres::TerminationTypeToString(s.ceres.termination_type))
                      : r.options.ceres.max_num_iterations > 0 ? "converged_before_refinement"
                                                               : "no_refinement"},
      {"outcome", SolveOutcomeToString(s.outcome)},
      {"spline_start", SplineStartToString(s.spline_start)},
      {"policy_iteration_rejected", s.policy_iteration_rejected},
      {"message", s.ceres.message},
      {"refinement_note", s.refinement_note},
      {"minimizer", Lower(ceres::MinimizerTypeToString(r.options.ceres.minimizer_type))},
      {"trust_region_strategy",
       Lower(ceres::TrustRegionStrategyTypeToString(r.options.ceres.trust_region_strategy_type))},
      {"line_search_direction",
       Lower(ceres::LineSearchDirectionTypeToString(r.options.ceres.line_search_direction_type))},
      {"linear_solver", Lower(ceres::LinearSolverTypeToString(r.options.ceres.linear_solver_type))},
      {"preconditioner",
       Lower(ceres::PreconditionerTypeToString(r.options.ceres.preconditioner_type))},
      {"jacobian", JacobianTypeToString(r.options.jacobian)},
      {"residual_weighting", ResidualWeightingToString(r.options.residual_weighting)},
      {"whitened", s.whitened},
      {"whitening_floor", NumberOrNull(s.whitened, s.whitening_floor)},
      {"num_points", s.num_points},
      {"num_hidden", s.num_hidden},
      {"weight_scale", r.options.model.weight_scale},
      {"basis", r.model.is_spline() ? "spline" : "neurons"}};
  if (r.model.is_spline()) {
    const Eigen::VectorXi& cells = r.model.grid().cells();
    j["solver"]["spline_cells"] = std::vector<int>(cells.data(), cells.data() + cells.size());
    j["solver"]["spline_spacing"] = r.options.model.spline_spacing;
    j["solver"]["spline_points_per_cell"] = r.options.spline_points_per_cell;
  }
  j["validation"] = {
      {"points", v.points},
      {"max_abs_residual", v.max_abs_residual},
      {"rms_residual", v.rms_residual},
      {"max_abs_value", v.max_abs_value},
      {"max_value_rounding", v.max_value_rounding},
      {"max_abs_value_error", NumberOrNull(v.has_exact_value, v.max_abs_value_error)},
      {"rms_value_error", NumberOrNull(v.has_exact_value, v.rms_value_error)},
      {"max_abs_control_error", NumberOrNull(v.has_exact_control, v.max_abs_control_error)},
      {"max_abs_exact_value", NumberOrNull(v.has_exact_value, v.max_abs_exact_value)}};
  const StabilityReport& st = r.assessment.stability;
  nlohmann::json eigenvalues = nlohmann::json::array();
  for (int i = 0; i < st.eigenvalues.size(); ++i) {
    eigenvalues.push_back({st.eigenvalues[i].real(), st.eigenvalues[i].imag()});
  }
  j["stability"] = {{"stabilising", st.stabilising},
                    {"closed_loop_eigenvalues", eigenvalues},
                    {"max_real_part", st.max_real_part},
                    {"closed_loop_drift_at_origin", st.closed_loop_drift_at_origin},
                    {"hessian_mismatch_vs_lqr", NumberOrNull(st.lqr_available,
                                                             st.hessian_mismatch)},
                    {"message", st.message}};
  j["closed_loop"] = ClosedLoopJson(r.assessment.closed_loop.report, r.simulation);
  j["training_region"] = RegionJson(r);
  j["rollouts"] = RolloutJson(r.summary);
  j["sublevel_set"] = {{"level", NumberOrNull(true, r.assessment.sublevel.level)},
                       {"domain_points", r.assessment.sublevel.domain_points},
                       {"domain_fraction", r.assessment.sublevel.domain_fraction},
                       {"not_decreasing", r.assessment.sublevel.not_decreasing}};
  if (r.verify_starts.rows() > 0) {
    j["verification"] = VerificationJson(r.assessment.verification, r.verify_options);
    if (r.basis_fit) j["verification"]["basis_fit"] = BasisFitJson(*r.basis_fit);
  }
  const Verdict verdict = Judge(r);
  j["verdict"] = {{"exit_code", verdict.code},
                  {"messages", verdict.messages},
                  {"fit_ratio", NumberOrNull(true, verdict.fit_ratio)}};
  return j.dump(2) + "\n";
}

std::string TrajectoriesCsv(const MonteCarloResult& runs, int num_states, int num_controls) {
  std::ostringstream out;
  out << std::setprecision(12) << "id,t";
  for (int i = 0; i < num_states; ++i) out << ",x" << i + 1;
  for (int k = 0; k < num_controls; ++k) out << ",u" << k + 1;
  out << ",cost,policy\n";
  const std::pair<const char*, const std::vector<Trajectory>*> policies[] = {
      {"xtfc", &runs.learned}, {"lqr", &runs.lqr}, {"exact", &runs.exact}};
  for (const auto& [name, trajectories] : policies) {
    for (size_t id = 0; id < trajectories->size(); ++id) {
      const Trajectory& t = (*trajectories)[id];
      for (size_t s = 0; s < t.t.size(); ++s) {
        out << id << "," << t.t[s];
        for (int i = 0; i < num_states; ++i) out << "," << t.x[s * num_states + i];
        for (int k = 0; k < num_controls; ++k) out << "," << t.u[s * num_controls + k];
        out << "," << t.cost[s] << "," << name << "\n";
      }
    }
  }
  return out.str();
}

std::string LossHistoryCsv(const SolverSummary& s) {
  std::ostringstream out;
  out << std::setprecision(17)
      << "iteration,cost,gradient_norm,seconds,iteration_seconds,linear_solver_iterations\n";
  for (const ceres::IterationSummary& h : s.ceres.iterations) {
    out << h.iteration << "," << h.cost << "," << h.gradient_norm << ","
        << h.cumulative_time_in_seconds << "," << h.iteration_time_in_seconds << ","
        << h.linear_solver_iterations << "\n";
  }
  return out.str();
}

std::string ValueGridCsv(const RunRecord& r) {
  std::ostringstream out;
  out << std::setprecision(17);
  for (int i = 0; i < r.num_states; ++i) out << "x" << i + 1 << ",";
  out << "V,V_exact,abs_error,residual\n";
  for (int p = 0; p < r.assessment.validation_points.rows(); ++p) {
    for (int i = 0; i < r.num_states; ++i) out << r.assessment.validation_points(p, i) << ",";
    for (int c = 0; c < 4; ++c) {
      const double value = r.assessment.validation_values(p, c);
      if (std::isfinite(value)) out << value;
      out << (c == 3 ? "\n" : ",");
    }
  }
  return out.str();
}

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

}  // namespace

// Reads n-column states; names gets the header's names or x1..xn.
bool StateReader::Open(const char* flag, const std::string& path, int num_states,
                       std::string* error) {
  prefix_ = std::string("--") + flag + ": ";
  path_ = path;
  n_ = num_states;
  rows_ = 0;
  line_number_ = 0;
  names_.clear();
  in_.close();
  in_.clear();
  if (std::filesystem::is_directory(path)) {
    *error = prefix_ + path + " is a directory";
    return false;
  }
  in_.open(path);
  if (!in_) {
    *error = prefix_ + "cannot open " + path;
    return false;
  }
  return true;
}

bool StateReader::Next(int max_rows, PointMatrix* chunk, std::string* error) {
  std::vector<double> values;
  values.reserve(static_cast<size_t>(std::min(max_rows, 4096)) * n_);
  int rows = 0;
  std::string line;
  std::vector<double> row(n_);
  while (rows < max_rows && std::getline(in_, line)) {
    ++line_number_;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::vector<std::string> fields = SplitCsv(line);
    if (static_cast<int>(fields.size()) != n_) {
      *error = prefix_ + "line " + std::to_string(line_number_) + " has " +
               std::to_string(fields.size()) + " columns, the model has " + std::to_string(n_) +
               " states";
      return false;
    }
    int numbers = 0;
    for (int i = 0; i < n_; ++i) numbers += ToNumber(fields[i], &row[i]);
    if (numbers < n_) {
      // A header has no numbers: "0.1,abc" is a bad first row, not names.
      if (rows_ == 0 && names_.empty() && numbers == 0) {
        names_ = fields;  // the header
        continue;
      }
      *error = prefix_ + "line " + std::to_string(line_number_) + " is not " +
               std::to_string(n_) + " finite numbers";
      return false;
    }
    values.insert(values.end(), row.begin(), row.end());
    ++rows;
    ++rows_;
  }
  if (in_.bad()) {
    *error = prefix_ + "cannot read " + path_;
    return false;
  }
  if (rows == 0 && rows_ == 0) {
    *error = prefix_ + path_ + " holds no states";
    return false;
  }
  if (names_.empty()) {
    for (int i = 0; i < n_; ++i) names_.push_back("x" + std::to_string(i + 1));
  }
  *chunk = Eigen::Map<PointMatrix>(values.data(), rows, n_);
  return true;
}

bool ReadStates(const char* flag, const std::string& path, int n, PointMatrix* states,
                std::vector<std::string>* names, std::string* error) {
  StateReader reader;
  if (!reader.Open(flag, path, n, error) ||
      !reader.Next(std::numeric_limits<int>::max(), states, error)) {
    return false;
  }
  *names = reader.names();
  return true;
}


std::string VerificationStatistics(const VerificationReport& report) {
  const VerificationSummary& f = report.summary;
  std::ostringstream out;
  out << std::setprecision(3);
  auto at = [&](int start) {
    if (start < 0 || start >= static_cast<int>(report.starts.size())) return;
    out << " at [";
    const Eigen::VectorXd& x0 = report.starts[start].x0;
    for (int i = 0; i < x0.size(); ++i) out << (i ? ", " : "") << x0[i];
    out << "]";
  };
  out << "  verified           " << f.verified << " (optimiser error <= " << f.max_j_opt_error
      << " of J_opt; " << f.optimizer_failures << " failed)\n"
      << "  |V - J_opt|/J_opt  median " << f.median_value_error << ", max " << f.max_value_error;
  at(f.worst_value_start);
  out << "\n"
      << "  (J - J_opt)/J_opt  median " << f.median_learned_gap << ", max " << f.max_learned_gap
      << " (limited LQR: median " << f.median_lqr_gap << ", max " << f.max_lqr_gap << ")\n"
      << "  worse than LQR     " << f.learned_worse_than_lqr << " starts";
  if (f.learned_worse_than_lqr > 0 && f.max_excess_over_lqr > 0) {
    out << ", by at most " << f.max_excess_over_lqr << " of J_lqr";
    at(f.worst_excess_start);
  }
  out << "\n";
  if (f.continued > 0) {
    out << "  continued          " << f.continued
        << " starts (a neighbour's optimal trajectory led to a lower optimum)\n";
  }
  if (f.two_optima > 0) {
    out << "  two optima         " << f.two_optima
        << " starts (two trajectory families: V* may have a kink near them)\n";
  }
  return out.str();
}

std::string VerificationCsv(const VerificationReport& report, int num_states) {
  std::ostringstream out;
  out << std::setprecision(12) << "id";
  for (int i = 0; i < num_states; ++i) out << ",x" << i + 1;
  out << ",j_opt,j_opt_error,optimizer_converged,horizon,intervals,value,value_error,j_learned,"
         "learned_gap,learned_converged,j_lqr,lqr_gap,lqr_converged,reoptimized,other_optimum,"
         "continued,seconds\n";
  auto number = [&](double value) {
    if (std::isfinite(value)) out << value;
    else if (std::isinf(value)) out << (value > 0 ? "inf" : "-inf");
  };
  for (size_t k = 0; k < report.starts.size(); ++k) {
    const StartVerification& v = report.starts[k];
    out << k;
    for (int i = 0; i < num_states; ++i) out << "," << v.x0[i];
    for (double value : {v.j_opt, v.j_opt_error}) {
      out << ",";
      number(value);
    }
    out << "," << v.optimizer_converged << ",";
    number(v.horizon);
    out << "," << v.intervals;
    for (double value : {v.value, v.value_error, v.j_learned, v.learned_gap}) {
      out << ",";
      number(value);
    }
    out << "," << v.learned_converged;
    for (double value : {v.j_lqr, v.lqr_gap}) {
      out << ",";
      number(value);
    }
    out << "," << v.lqr_converged << "," << v.reoptimized << ",";
    number(v.other_optimum);
    out << "," << v.continued << "," << v.seconds << "\n";
  }
  return out.str();
}

std::string VerificationSummaryJson(const VerificationReport& report,
                                    const VerificationOptions& options,
                                    const BasisFitReport* basis_fit) {
  nlohmann::json j = VerificationJson(report, options);
  if (basis_fit != nullptr) j["basis_fit"] = BasisFitJson(*basis_fit);
  return j.dump(2) + "\n";
}

std::vector<std::string> SharedProblemParameters() {
  return {"domain_lower", "domain_upper", "control_weight", "control_limit", "u_min", "u_max"};
}

namespace {

// gflags keeps pointers to a flag's name, help, file and storage: they live as long as the program.
struct ParameterFlag {
  std::string name, help, current, initial;
};
std::deque<ParameterFlag>& ParameterFlags() {
  static auto* flags = new std::deque<ParameterFlag>;
  return *flags;
}
// The file gflags records for a parameter flag: not this file, so OwnFlags leaves them out.
constexpr char kParameterFlagFile[] = "problem parameter";

}  // namespace

void RegisterParameterFlags(const ParameterList& parameters) {
  for (const Parameter& p : parameters.parameters()) {
    gflags::CommandLineFlagInfo info;
    CHECK(!gflags::GetCommandLineFlagInfo(p.name.c_str(), &info))
        << "problem parameter '" << p.name << "' has the name of a flag this program already has"
        << " (defined in " << info.filename << ")";
    ParameterFlag& flag = ParameterFlags().emplace_back();
    flag.name = p.name;
    flag.help = p.help;
    flag.current = flag.initial = p.get();
    gflags::FlagRegisterer registerer(flag.name.c_str(), flag.help.c_str(), kParameterFlagFile,
                                      &flag.current, &flag.initial);
  }
}

bool FlagGiven(const std::string& name) {
  gflags::CommandLineFlagInfo info;
  return gflags::GetCommandLineFlagInfo(name.c_str(), &info) && !info.is_default;
}

bool ParametersFromFlags(const ParameterList& parameters, std::string* error) {
  for (const Parameter& p : parameters.parameters()) {
    gflags::CommandLineFlagInfo info;
    if (!gflags::GetCommandLineFlagInfo(p.name.c_str(), &info) || info.is_default) continue;
    std::string reason;
    if (!p.set(info.current_value, &reason)) {
      *error = "--" + p.name + ": " + reason;
      return false;
    }
  }
  return true;
}

bool BasisFitFromFlags(int64_t starts, std::string* error) {
  if (!FLAGS_basis_fit) {
    if (!FLAGS_basis_sizes.empty()) {
      *error = "--basis_sizes: needs --basis_fit";
      return false;
    }
    return true;
  }
  std::vector<int> sizes;
  if (!BasisSizesFromFlags(&sizes, error)) return false;
  const int needed = 2 * BasisFitOptions().holdout_every;
  if (starts < needed) {
    *error = "--basis_fit: refits the features to the verification's J_opt and needs at least " +
             std::to_string(needed) + " starts (--verify_starts, or xtfc_verify's --num_starts "
             "or --starts), got " + std::to_string(starts);
    return false;
  }
  return true;
}

std::optional<BasisFitReport> BasisFitIfAsked(const ValueModel& model,
                                              const VerificationReport& report,
                                              const Eigen::VectorXd& lower,
                                              const Eigen::VectorXd& upper) {
  if (!FLAGS_basis_fit || report.starts.empty()) return std::nullopt;
  BasisFitOptions options;
  options.seed = DeriveSeed(FLAGS_seed, 9);
  std::string error;
  // BasisFitFromFlags has checked the flag; a bad one here is a programming error.
  CHECK(BasisSizesFromFlags(&options.sizes, &error)) << error;
  options.lower = lower;
  options.upper = upper;
  return FitBasisToOptimum(model, report, options);
}

int ReportVerification(const std::string& title, const VerificationReport& report,
                       const VerificationOptions& options, int num_states,
                       const SavedModel* saved) {
  const VerificationSummary& f = report.summary;
  std::string error;
  std::cout << std::setprecision(3) << title << ": " << f.starts
            << " starts, " << f.seconds << " s\n"
            << VerificationStatistics(report);
  std::optional<BasisFitReport> fit;
  if (saved != nullptr) {
    fit = BasisFitIfAsked(saved->model, report, saved->domain_lower, saved->domain_upper);
  }
  if (fit) std::cout << BasisFitText(*fit);
  if (!FLAGS_output_dir.empty()) {
    if (!PublishOutputSet(FLAGS_output_dir,
                          {{"verification.csv", VerificationCsv(report, num_states)},
                           {"verification.json",
                            VerificationSummaryJson(report, options, fit ? &*fit : nullptr)}},
                          &error)) {
      return Fail("--output_dir: " + error);
    }
  }
  int code = kSuccess;
  if (f.optimizer_failures > 0) {
    for (const StartVerification& v : report.starts) {
      if (!v.optimizer_success || !v.optimizer_converged) {
        std::cerr << "verdict: the trajectory optimiser did not converge from x0 = ["
                  << v.x0.transpose() << "]: " << v.optimizer_message << "\n";
      }
    }
    code = kSolveFailed;
  }
  if (f.verified > 0 && !(f.median_value_error <= FLAGS_cost_gap_tolerance)) {
    std::cerr << "verdict: V is off the trajectory optimum: median |V - J_opt| / J_opt = "
              << f.median_value_error << " (--cost_gap_tolerance=" << FLAGS_cost_gap_tolerance
              << ")\n";
    code = kClosedLoopContradicts;
  }
  if (f.learned_worse_than_lqr > 0) {
    std::cerr << "verdict: the learned closed loop does worse than the limited LQR controller "
                 "from "
              << f.learned_worse_than_lqr << " of " << f.verified << " starts\n";
    code = kClosedLoopContradicts;
  }
  return code;
}

bool ExportOptionsFromFlags(CExportOptions* options, std::string* error) {
  if (FLAGS_output_dir.empty()) {
    *error = "--output_dir: required for an export";
    return false;
  }
  options->prefix = FLAGS_prefix;
  if (FLAGS_input_matrix == "auto") {
    options->input_matrix = InputMatrixExport::kAuto;
  } else if (FLAGS_input_matrix == "constant") {
    options->input_matrix = InputMatrixExport::kConstant;
  } else if (FLAGS_input_matrix == "hook") {
    options->input_matrix = InputMatrixExport::kHook;
  } else {
    *error = BadChoice("input_matrix", FLAGS_input_matrix, "auto, constant, hook");
    return false;
  }
  if (!options->IsValid(error)) {
    *error = "--" + *error;
    return false;
  }
  return true;
}

bool RejectExportFlags(std::string* error, const std::string& tool) {
  for (const char* name : {"export_c", "prefix", "input_matrix"}) {
    if (FlagGiven(name)) {
      *error = std::string("--") + name +
               (tool.empty() ? ": exports a saved model: give --model=M --export_c"
                             : ": " + tool + " does not export; xtfc_export --model=M or the "
                               "model's driver (--model=M --export_c) does");
      return false;
    }
  }
  return true;
}

int WriteExport(const CExport& code, const CExportOptions& options, const std::string& title,
                int num_hidden) {
  std::string error;
  if (!PrepareOutputs(&error)) return Fail(error);
  const std::string base = FLAGS_output_dir + "/" + options.prefix;
  if (!WriteFilesAtomically({{base + ".h", code.header}, {base + ".c", code.source}}, &error)) {
    return Fail("--output_dir: " + error);
  }
  std::cout << title << ": " << base << ".h, " << base << ".c (" << num_hidden << " neurons"
            << (code.input_matrix_hook ? "; supply " + options.prefix + "_input_matrix and " +
                                             options.prefix + "_input_matrixf"
                                       : "; B folded in")
            << ")\n";
  return kSuccess;
}

SavedModelFlags GetSavedModelFlags() {
  return {FLAGS_model, FLAGS_points, FLAGS_out, FLAGS_save_model, FLAGS_export_c};
}

bool RejectTrainingFlags(std::string* error) {
  static const char* const kOnSavedModels[] = {
      "model",         "points",         "out",           "output_dir",     "seed",
      "verify_starts", "verify_threads", "verify_tolerance", "verify_learned_guess",
      "verify_neighbours", "fit_tolerance", "cost_gap_tolerance", "x0", "mc_trajectories",
      "horizon", "output_step", "ode_abs_tolerance", "ode_rel_tolerance",
      "convergence_tolerance",
      "export_c",      "prefix",         "input_matrix",  "basis_fit",     "basis_sizes",
      "save_model"};  // --save_model has its own message (Main)
  const std::vector<std::string> shared = SharedProblemParameters();
  for (const auto& flag : OwnFlags()) {
    if (flag.is_default ||
        std::find(std::begin(kOnSavedModels), std::end(kOnSavedModels), flag.name) !=
            std::end(kOnSavedModels) ||
        std::find(shared.begin(), shared.end(), flag.name) != shared.end()) {
      continue;
    }
    *error = "--" + flag.name + ": a training setting, not used with --model (the saved model's "
             "own were used to train it)";
    return false;
  }
  return true;
}

int CountOutsideTrainingBox(const SavedModel& saved, const PointMatrix& states) {
  int outside = 0;
  for (int r = 0; r < states.rows(); ++r) {
    const auto x = states.row(r).transpose().array();
    outside += (x < saved.training_lower.array()).any() || (x > saved.training_upper.array()).any();
  }
  return outside;
}

void WarnOutsideTrainingBox(int64_t outside, int64_t total) {
  if (outside > 0) {
    std::cerr << "warning: " << outside << " of " << total
              << " states lie outside the model's training box, where the HJB was not "
                 "enforced: V and u there are extrapolated\n";
  }
}

int WarnOutsideTrainingBox(const SavedModel& saved, const PointMatrix& states) {
  const int outside = CountOutsideTrainingBox(saved, states);
  WarnOutsideTrainingBox(outside, states.rows());
  return outside;
}

namespace {

// gflags meets an unknown flag or a value it cannot parse with its own "ERROR: ..." line; each
// is checked here first, so every input error is one "error: --flag: reason" line and exit 1.
void CheckFlagsParse(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--") break;
    if (arg.size() < 2 || arg[0] != '-') continue;
    arg = arg.substr(arg[1] == '-' ? 2 : 1);
    const size_t eq = arg.find('=');
    const std::string name = arg.substr(0, eq);
    gflags::CommandLineFlagInfo info;
    if (!gflags::GetCommandLineFlagInfo(name.c_str(), &info)) {
      // --noname negates a bool flag.
      if (eq == std::string::npos && name.rfind("no", 0) == 0 &&
          gflags::GetCommandLineFlagInfo(name.substr(2).c_str(), &info) && info.type == "bool") {
        continue;
      }
      std::exit(Fail("--" + name + ": unknown flag"));
    }
    // gflags' own flag-file and environment flags read files and variables: gflags checks them.
    if (name == "flagfile" || name == "fromenv" || name == "tryfromenv") continue;
    std::string value;
    if (eq != std::string::npos) {
      value = arg.substr(eq + 1);
    } else if (info.type == "bool") {
      continue;
    } else if (i + 1 < argc) {
      value = argv[++i];
    } else {
      std::exit(Fail("--" + name + ": needs a value"));
    }
    // Sets it as the parse below will: the command line's last value wins either way.
    if (gflags::SetCommandLineOption(name.c_str(), value.c_str()).empty()) {
      std::exit(Fail("--" + name + ": '" + value + "' is not a valid " + info.type));
    }
  }
}

}  // namespace

std::string FlagOnCommandLine(int argc, char** argv, const std::string& name) {
  std::string value;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--") break;
    if (arg.rfind("--", 0) == 0) {
      arg = arg.substr(2);
    } else if (arg.rfind("-", 0) == 0) {
      arg = arg.substr(1);
    } else {
      continue;
    }
    if (arg == name && i + 1 < argc) {
      value = argv[++i];
    } else if (arg.rfind(name + "=", 0) == 0) {
      value = arg.substr(name.size() + 1);
    }
  }
  return value;
}

void Init(const char* usage, int* argc, char*** argv) {
  gflags::SetUsageMessage(usage);
  CheckFlagsParse(*argc, *argv);
  gflags::ParseCommandLineNonHelpFlags(argc, argv, true);
  // Asked-for help is a success; gflags' own handler exits 1 after printing it.
  std::string help, helpfull;
  if ((gflags::GetCommandLineOption("help", &help) && help == "true") ||
      (gflags::GetCommandLineOption("helpfull", &helpfull) && helpfull == "true")) {
    gflags::ShowUsageWithFlags((*argv)[0]);
    std::exit(kSuccess);
  }
  gflags::HandleCommandLineHelpFlags();
  google::InitGoogleLogging((*argv)[0]);
  FLAGS_logtostderr = true;
  // Every input is a flag: a stray word is a typo (a missing "--"), not something to ignore.
  if (*argc > 1) std::exit(Fail(std::string("unexpected argument '") + (*argv)[1] + "'"));
}

bool WriteFileAtomically(const std::string& path, const std::string& text, std::string* error) {
  return WriteAll({{path, text}}, error);
}

bool WriteFilesAtomically(const std::vector<std::pair<std::string, std::string>>& files,
                          std::string* error) {
  return WriteAll(files, error);
}

int Fail(const std::string& message) {
  std::cerr << "error: " << message << "\n";
  return kBadInput;
}

bool ParseList(const std::string& text, std::vector<double>* values, std::string* error) {
  values->clear();
  if (!text.empty() && text.back() == ',') {
    *error = "empty value after the last ','";
    return false;
  }
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    char* end = nullptr;
    const double value = std::strtod(item.c_str(), &end);
    // strtod skips the spaces before a number; these are the ones after it ("0.5 ,0.5").
    const char* rest = end;
    while (rest != nullptr && (*rest == ' ' || *rest == '\t')) ++rest;
    if (item.empty() || end == item.c_str() || *rest != '\0') {
      *error = "'" + item + "' is not a number";
      return false;
    }
    values->push_back(value);
  }
  if (values->empty()) {
    *error = "empty list";
    return false;
  }
  return true;
}

bool ParseVectorFlag(const char* flag, const std::string& text, int size, bool broadcast,
                     Eigen::VectorXd* values, std::string* error) {
  std::vector<double> list;
  std::string reason;
  if (!ParseList(text, &list, &reason)) {
    *error = std::string("--") + flag + ": " + reason;
    return false;
  }
  if (broadcast && list.size() == 1) list.assign(size, list[0]);
  if (static_cast<int>(list.size()) != size) {
    *error = std::string("--") + flag + ": expected " + std::to_string(size) + " values, got " +
             std::to_string(list.size());
    return false;
  }
  *values = Eigen::Map<Eigen::VectorXd>(list.data(), size);
  return true;
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string SharedFlagValue(const std::string& name) {
  if (name == "domain_lower") return FLAGS_domain_lower;
  if (name == "domain_upper") return FLAGS_domain_upper;
  if (name == "control_weight") return FLAGS_control_weight;
  if (name == "control_limit") return FLAGS_control_limit;
  if (name == "u_min") return FLAGS_u_min;
  if (name == "u_max") return FLAGS_u_max;
  LOG(FATAL) << "'" << name << "' is not a shared problem parameter";
  return "";
}

bool ParseProblemParameters(int num_states, int num_controls, const ParameterLookup& lookup,
                            Eigen::VectorXd* lower, Eigen::VectorXd* upper,
                            Eigen::MatrixXd* control_weight, ControlLimitType* limit_type,
                            Eigen::VectorXd* u_min, Eigen::VectorXd* u_max, std::string* error) {
  const std::string domain_lower = lookup("domain_lower"), domain_upper = lookup("domain_upper"),
                    weight = lookup("control_weight"), limit = lookup("control_limit"),
                    u_min_text = lookup("u_min"), u_max_text = lookup("u_max");
  // An unset flag leaves its output as it was (the problem's default).
  auto vector_flag = [&](const char* name, const std::string& text, int size, bool broadcast,
                         Eigen::VectorXd* out) {
    return text.empty() || ParseVectorFlag(name, text, size, broadcast, out, error);
  };
  if (!vector_flag("domain_lower", domain_lower, num_states, false, lower) ||
      !vector_flag("domain_upper", domain_upper, num_states, false, upper)) {
    return false;
  }
  std::string reason;
  if (!internal::ValidateDomain(*lower, *upper, &reason)) {
    *error = "--domain_lower/--domain_upper: " + reason;
    return false;
  }
  if (!weight.empty()) {
    Eigen::VectorXd r;
    if (!vector_flag("control_weight", weight, num_controls * num_controls, false,
                     &r)) {
      return false;
    }
    *control_weight = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic,
                                               Eigen::RowMajor>>(r.data(), num_controls,
                                                                 num_controls);
    if (!internal::ValidateControlWeight(*control_weight, &reason)) {
      *error = "--control_weight: " + reason;
      return false;
    }
  }
  const bool has_bounds = !u_max_text.empty() || !u_min_text.empty();
  if (!vector_flag("u_max", u_max_text, num_controls, true, u_max) ||
      !vector_flag("u_min", u_min_text, num_controls, true, u_min)) {
    return false;
  }
  if (!u_max_text.empty() && u_min_text.empty()) *u_min = -*u_max;
  if (!u_min_text.empty() && u_max_text.empty()) *u_max = -*u_min;
  if (!limit.empty()) {
    if (!StringToControlLimitType(limit, limit_type)) {
      *error = BadChoice("control_limit", limit, "none, clip, tanh");
      return false;
    }
  } else if (has_bounds) {
    *limit_type = ControlLimitType::kClip;
  }
  if (*limit_type != ControlLimitType::kNone && !has_bounds &&
      !(u_max->allFinite() && u_min->allFinite())) {
    *error = "--control_limit=" + limit + " needs --u_max (and optionally --u_min)";
    return false;
  }
  if (!internal::ValidateControlLimits(*limit_type, *u_min, *u_max, *control_weight, &reason)) {
    *error = "--u_min/--u_max: " + reason;
    return false;
  }
  return true;
}

// Refuses sizes whose dense matrices cannot fit in this machine's memory, before any work: the
// solve holds one (M + N) x N double matrix at a time (the warm start's and policy iteration's QR
// workspace, then Ceres' Jacobian), M growing by the training region's share, plus the feature
// slopes where they are cached (at most kSlopeCacheBytes) and a quarter for the rest (whitening,
// per-thread rows, the collocation set's other data). The rollout fit's K data rows are in that
// matrix too, and held twice more beside it (the fit's own rows beside the QR's; the residual
// block's and its whitened copy beside Ceres').
bool CheckMemory(int num_points, int num_hidden, double point_share, int data_rows,
                 std::string* error) {
  const double points = num_points * (1.0 + point_share);
  const double rows = points + num_hidden + 3.0 * data_rows;
  const double slopes = 8.0 * points * num_hidden;
  const double bytes =
      1.25 * 8.0 * rows * num_hidden + (slopes <= kSlopeCacheBytes ? slopes : 0.0);
  const double memory = static_cast<double>(sysconf(_SC_PHYS_PAGES)) * sysconf(_SC_PAGE_SIZE);
  if (memory > 0 && bytes > 0.8 * memory) {
    std::ostringstream out;
    out << std::setprecision(3) << "--num_points/--num_hidden: " << num_points << " x "
        << num_hidden << " needs about " << bytes / 1e9 << " GB";
    if (data_rows > 0) {
      out << " with the rollout fit's " << data_rows << " data rows (--rollout_starts)";
    }
    out << ", more than this machine's " << memory / 1e9 << " GB";
    *error = out.str();
    return false;
  }
  return true;
}

bool OptionsFromFlags(int num_states, SolverOptions* options, std::string* error) {
  ValueModelOptions& model = options->model;
  if (!StringToBasis(FLAGS_basis, &model.basis)) {
    *error = BadChoice("basis", FLAGS_basis, "neurons, spline");
    return false;
  }
  if (model.basis == Basis::kSpline && num_states > kMaxSplineStates) {
    *error = "--basis=" + internal::TooManySplineStates(num_states);
    return false;
  }
  model.spline_spacing = FLAGS_spline_spacing;
  options->spline_points_per_cell = FLAGS_spline_points_per_cell;
  options->spline_weight_exponent = FLAGS_spline_weight_exponent;
  model.num_hidden = FLAGS_num_hidden;
  if (!StringToActivation(FLAGS_activation, &model.activation)) {
    *error = BadChoice("activation", FLAGS_activation, "swish, tanh");
    return false;
  }
  model.slope = FLAGS_slope;
  model.weight_scale = FLAGS_weight_scale;
  model.bias_scale = FLAGS_bias_scale;
  if (!StringToOriginConstraint(FLAGS_origin_constraint, &model.origin_constraint)) {
    *error = BadChoice("origin_constraint", FLAGS_origin_constraint, "value, value_and_gradient");
    return false;
  }
  model.seed = DeriveSeed(FLAGS_seed, 0);
  options->sampling_seed = DeriveSeed(FLAGS_seed, 1);
  options->num_points = FLAGS_num_points;
  if (!StringToSampling(FLAGS_sampling, &options->sampling)) {
    *error = BadChoice("sampling", FLAGS_sampling, "uniform, sobol, halton, grid");
    return false;
  }
  if (!StringToWarmStart(FLAGS_warm_start, &options->warm_start)) {
    *error = BadChoice("warm_start", FLAGS_warm_start, "none, quadratic, lqr");
    return false;
  }
  options->warm_start_regularization = FLAGS_warm_start_regularization;
  options->policy_iterations = FLAGS_policy_iterations;
  options->regularization = FLAGS_regularization;
  options->residual_tolerance = FLAGS_residual_tolerance;
  options->stall_tolerance = FLAGS_stall_tolerance;
  options->whiten = FLAGS_whiten;
  options->whitening_floor = FLAGS_whitening_floor;
  options->cgnr_from_neurons = FLAGS_cgnr_from_neurons;
  if (!StringToTrainingRegion(FLAGS_training_region, &options->region.type)) {
    *error = BadChoice("training_region", FLAGS_training_region, "domain, trajectories");
    return false;
  }
  options->region.rounds = FLAGS_region_rounds;
  options->region.starts = FLAGS_region_starts;
  options->region.point_share = FLAGS_region_point_share;
  options->region.lqr_runs = FLAGS_region_lqr_runs;
  options->region.lqr_run_gap = FLAGS_region_lqr_run_gap;
  options->region.num_threads = FLAGS_region_threads;
  options->rollouts.starts = FLAGS_rollout_starts;
  options->rollouts.rounds = FLAGS_rollout_rounds;
  options->rollouts.weight = FLAGS_rollout_weight;
  options->rollouts.intervals = FLAGS_rollout_intervals;
  options->rollouts.num_threads = FLAGS_rollout_threads;
  options->rollouts.tolerance = FLAGS_rollout_tolerance;
  if (!StringToJacobianType(FLAGS_jacobian, &options->jacobian)) {
    *error = BadChoice("jacobian", FLAGS_jacobian, "structured, autodiff");
    return false;
  }
  if (!StringToResidualWeighting(FLAGS_residual_weighting, &options->residual_weighting)) {
    *error = BadChoice("residual_weighting", FLAGS_residual_weighting, "uniform, relative");
    return false;
  }
  ceres::Solver::Options& c = options->ceres;
  if (!ceres::StringToMinimizerType(FLAGS_minimizer, &c.minimizer_type)) {
    *error = BadChoice("minimizer", FLAGS_minimizer, "trust_region, line_search");
    return false;
  }
  if (!ceres::StringToTrustRegionStrategyType(FLAGS_trust_region_strategy,
                                              &c.trust_region_strategy_type)) {
    *error = BadChoice("trust_region_strategy", FLAGS_trust_region_strategy,
                       "levenberg_marquardt, dogleg");
    return false;
  }
  if (!ceres::StringToDoglegType(FLAGS_dogleg, &c.dogleg_type)) {
    *error = BadChoice("dogleg", FLAGS_dogleg, "traditional_dogleg, subspace_dogleg");
    return false;
  }
  if (!ceres::StringToLinearSolverType(FLAGS_linear_solver, &c.linear_solver_type)) {
    *error = BadChoice("linear_solver", FLAGS_linear_solver,
                       "dense_qr, dense_normal_cholesky, sparse_normal_cholesky, cgnr, "
                       "dense_schur, sparse_schur, iterative_schur");
    return false;
  }
  if (!ceres::StringToDenseLinearAlgebraLibraryType(FLAGS_dense_linear_algebra_library,
                                                    &c.dense_linear_algebra_library_type)) {
    *error = BadChoice("dense_linear_algebra_library", FLAGS_dense_linear_algebra_library,
                       "eigen, lapack");
    return false;
  }
  if (!ceres::StringToPreconditionerType(FLAGS_preconditioner, &c.preconditioner_type)) {
    *error = BadChoice("preconditioner", FLAGS_preconditioner,
                       "identity, jacobi, schur_jacobi, cluster_jacobi, cluster_tridiagonal");
    return false;
  }
  if (!(FLAGS_eta > 0) || !std::isfinite(FLAGS_eta)) {
    *error = "--eta: must be positive and finite, got " + std::to_string(FLAGS_eta);
    return false;
  }
  if (FLAGS_max_linear_solver_iterations < 1) {
    *error = "--max_linear_solver_iterations: must be at least 1, got " +
             std::to_string(FLAGS_max_linear_solver_iterations);
    return false;
  }
  c.eta = FLAGS_eta;
  c.max_linear_solver_iterations = FLAGS_max_linear_solver_iterations;
  if (!ceres::StringToLineSearchDirectionType(FLAGS_line_search_direction,
                                              &c.line_search_direction_type)) {
    *error = BadChoice("line_search_direction", FLAGS_line_search_direction,
                       "lbfgs, bfgs, nonlinear_conjugate_gradient, steepest_descent");
    return false;
  }
  if (!ceres::StringToLineSearchType(FLAGS_line_search, &c.line_search_type)) {
    *error = BadChoice("line_search", FLAGS_line_search, "wolfe, armijo");
    return false;
  }
  c.max_lbfgs_rank = FLAGS_max_lbfgs_rank;
  if (FLAGS_max_num_iterations < 0) {
    *error = "--max_num_iterations: must be non-negative, got " +
             std::to_string(FLAGS_max_num_iterations);
    return false;
  }
  if (FLAGS_num_threads < 1) {
    *error = "--num_threads: must be at least 1, got " + std::to_string(FLAGS_num_threads);
    return false;
  }
  c.max_num_iterations = FLAGS_max_num_iterations;
  c.function_tolerance = FLAGS_function_tolerance;
  c.gradient_tolerance = FLAGS_gradient_tolerance;
  c.parameter_tolerance = FLAGS_parameter_tolerance;
  c.initial_trust_region_radius = FLAGS_initial_trust_region_radius;
  c.num_threads = FLAGS_num_threads;
  c.min_lm_diagonal = FLAGS_min_lm_diagonal;
  options->damping_floor = FLAGS_damping_floor;
  c.max_lm_diagonal = FLAGS_max_lm_diagonal;
  c.minimizer_progress_to_stdout = FLAGS_progress || VLOG_IS_ON(1);
  if (c.minimizer_progress_to_stdout) c.logging_type = ceres::PER_MINIMIZER_ITERATION;
  if (model.basis == Basis::kSpline) {
    // The spline's defaults for the Ceres flags left unset (a driver's own defaults are the
    // neurons'); a flag given is kept, even at the neurons' default value.
    const ceres::Solver::Options spline = internal::SplineCeresOptions();
    auto unset = [](const char* flag) {
      return gflags::GetCommandLineFlagInfoOrDie(flag).is_default;
    };
    if (unset("linear_solver")) c.linear_solver_type = spline.linear_solver_type;
    if (unset("trust_region_strategy") && !internal::IsIterative(c.linear_solver_type)) {
      c.trust_region_strategy_type = spline.trust_region_strategy_type;
    }
    if (unset("initial_trust_region_radius")) {
      c.initial_trust_region_radius = spline.initial_trust_region_radius;
    }
    if (unset("min_lm_diagonal")) c.min_lm_diagonal = spline.min_lm_diagonal;
    if (unset("max_lm_diagonal")) c.max_lm_diagonal = spline.max_lm_diagonal;
    if (unset("max_num_iterations")) c.max_num_iterations = spline.max_num_iterations;
    options->spline_ceres_defaults = false;
  }
  // The sizes and scale resolved here, so that the banner, the memory check and the outputs
  // show what runs.
  *options = options->ForDimension(num_states);
  std::string reason;
  if (!options->IsValid(&reason)) {
    *error = OptionMessageAsFlag(reason);
    return false;
  }
  const double share =
      options->region.type == TrainingRegion::kTrajectories ? options->region.point_share : 0.0;
  const int data_rows = options->rollouts.starts * options->rollouts.per_trajectory;
  // The spline's matrices are sparse: CheckSolvable bounds its grid and memory
  // (internal::CheckSplineSize).
  if (model.basis == Basis::kSpline) return true;
  return CheckMemory(options->num_points, options->model.num_hidden, share, data_rows, error);
}


bool SimulationFromFlags(SimulationOptions* options, std::string* error, const LqrResult* lqr) {
  options->horizon = FLAGS_horizon;
  if (!(FLAGS_horizon >= 0 && std::isfinite(FLAGS_horizon))) {
    std::ostringstream out;
    out << "--horizon: must be positive, or 0 for 20 LQR time constants, got " << FLAGS_horizon;
    *error = out.str();
    return false;
  }
  if (FLAGS_horizon == 0) {
    if (lqr == nullptr || !lqr->success || !(lqr->slowest_rate > 0)) {
      *error = "--horizon: 0 needs a stabilising LQR solution" +
               (lqr != nullptr && !lqr->message.empty() ? ": " + lqr->message : std::string());
      return false;
    }
    options->horizon = RolloutHorizon(*lqr);
  }
  options->output_step = FLAGS_output_step > 0 ? FLAGS_output_step : options->horizon / 200;
  options->abs_tolerance = FLAGS_ode_abs_tolerance;
  options->rel_tolerance = FLAGS_ode_rel_tolerance;
  options->convergence_tolerance = FLAGS_convergence_tolerance;
  if (FLAGS_output_step < 0 || std::isnan(FLAGS_output_step)) {
    std::ostringstream out;
    out << "--output_step: must be a non-negative number (0: the horizon / 200), got "
        << FLAGS_output_step;
    *error = out.str();
    return false;
  }
  std::string reason;
  if (!options->IsValid(&reason)) {
    *error = "--" + reason;
    return false;
  }
  // Every start's runs (learned, LQR and exact) are kept at every output step. (A count out of
  // range is StartsFromFlags' to report.)
  const double starts = 1.0 + FLAGS_mc_trajectories;
  const double samples = 3 * starts * (options->horizon / options->output_step);
  if (FLAGS_mc_trajectories >= 0 && FLAGS_mc_trajectories <= kMaxTrajectories &&
      samples > kMaxRecordedSamples) {
    std::ostringstream out;
    out << "--output_step: " << options->output_step << " over a horizon of " << options->horizon
        << " s from " << starts << " starts records about " << samples << " samples, over "
        << kMaxRecordedSamples << "; give a larger --output_step or fewer --mc_trajectories";
    *error = out.str();
    return false;
  }
  return true;
}

bool VerificationFromFlags(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                           VerificationOptions* options, PointMatrix* starts, std::string* error) {
  if (FLAGS_verify_starts < 0 || FLAGS_verify_starts > 100000) {
    *error = "--verify_starts: must be in [0, 100000], got " + std::to_string(FLAGS_verify_starts);
    return false;
  }
  if (FLAGS_verify_starts == 0) {
    for (const char* flag :
         {"verify_threads", "verify_tolerance", "verify_learned_guess", "verify_neighbours"}) {
      if (FlagGiven(flag)) {
        *error = std::string("--") + flag + ": sets the verification, which --verify_starts=N runs";
        return false;
      }
    }
  }
  options->num_threads = FLAGS_verify_threads;
  options->optimizer.tolerance = FLAGS_verify_tolerance;
  options->learned_guess = FLAGS_verify_learned_guess;
  options->neighbours = FLAGS_verify_neighbours;
  std::string reason;
  if (!options->IsValid(&reason)) {
    // The library names its options; these are the flags that set them.
    if (reason.rfind("num_threads", 0) == 0) reason = "--verify_threads: " + reason;
    else if (reason.rfind("tolerance", 0) == 0) reason = "--verify_tolerance: " + reason;
    else if (reason.rfind("neighbours", 0) == 0) reason = "--verify_neighbours: " + reason;
    *error = reason;
    return false;
  }
  for (const auto& [flag, value] : {std::pair<const char*, double>{"fit_tolerance",
                                                                   FLAGS_fit_tolerance},
                                    {"cost_gap_tolerance", FLAGS_cost_gap_tolerance}}) {
    if (!(std::isfinite(value) && value > 0)) {
      *error = std::string("--") + flag + ": must be positive and finite";
      return false;
    }
  }
  starts->resize(0, lower.size());
  if (FLAGS_verify_starts > 0) {
    *starts = SpreadPoints(lower, upper, FLAGS_verify_starts, DeriveSeed(FLAGS_seed, 8));
  }
  return true;
}

bool StartsFromFlags(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                     PointMatrix* starts, std::string* error) {
  const int n = static_cast<int>(lower.size());
  if (FLAGS_mc_trajectories < 0 || FLAGS_mc_trajectories > kMaxTrajectories) {
    *error = "--mc_trajectories: must be in [0, " + std::to_string(kMaxTrajectories) + "], got " +
             std::to_string(FLAGS_mc_trajectories);
    return false;
  }
  Eigen::VectorXd x0 = 0.9 * upper;
  if (!FLAGS_x0.empty()) {
    if (!ParseVectorFlag("x0", FLAGS_x0, n, false, &x0, error)) return false;
    if (!x0.allFinite()) {
      *error = "--x0: values must be finite";
      return false;
    }
    if (x0.isZero(0)) {
      // V(0) = J = 0 there, so neither the gap nor the comparison with the LQR is defined.
      *error = "--x0: the origin is the equilibrium; give a start away from it";
      return false;
    }
  }
  starts->resize(1 + FLAGS_mc_trajectories, n);
  starts->row(0) = x0.transpose();
  if (FLAGS_mc_trajectories > 0) {
    starts->bottomRows(FLAGS_mc_trajectories) = SamplePoints(
        Sampling::kUniform, lower, upper, FLAGS_mc_trajectories, DeriveSeed(FLAGS_seed, 7));
  }
  return true;
}

void SetDefault(const char* flag, const std::string& value) {
  CHECK(!gflags::SetCommandLineOptionWithMode(flag, value.c_str(), gflags::SET_FLAGS_DEFAULT)
             .empty())
      << "no flag --" << flag;
}

std::string OptionMessageAsFlag(const std::string& reason) {
  if (reason.rfind("ceres: ", 0) == 0) return reason;
  // Library names that are not one flag's.
  static const std::map<std::string, std::string> kFlags = {
      {"domain", "domain_lower/--domain_upper"}};
  const size_t colon = reason.find(':');
  const std::string name = reason.substr(0, colon);
  const auto it = kFlags.find(name);
  if (colon == std::string::npos || it == kFlags.end()) return "--" + reason;
  return "--" + it->second + reason.substr(colon);
}

bool CheckWritableFile(const std::string& flag, const std::string& path, std::string* error,
                       const std::vector<std::pair<std::string, std::string>>& inputs) {
  namespace fs = std::filesystem;
  std::error_code code;
  const fs::path file = path;
  const fs::path parent = file.has_parent_path() ? file.parent_path() : fs::path(".");
  if (fs::is_directory(file, code)) {
    *error = "--" + flag + ": " + path + " is a directory";
    return false;
  }
  // The file is replaced whole by a rename, which would put a regular file in place of a link,
  // a device or a pipe.
  const fs::file_status status = fs::symlink_status(file, code);
  if (fs::is_symlink(status)) {
    *error = "--" + flag + ": " + path + " is a symbolic link; give the file it points to";
    return false;
  }
  if (fs::exists(status) && !fs::is_regular_file(status)) {
    *error = "--" + flag + ": " + path + " is not a regular file (a device, pipe or socket)";
    return false;
  }
  for (const auto& [input, input_path] : inputs) {
    if (!input_path.empty() && fs::exists(status) && fs::equivalent(file, input_path, code)) {
      *error = "--" + flag + ": " + path + " is the --" + input + " file, which it would replace";
      return false;
    }
  }
  if (!fs::is_directory(parent, code) || access(parent.c_str(), W_OK | X_OK) != 0) {
    *error = "--" + flag + ": cannot write in " + parent.string() + "/: " +
             std::strerror(errno ? errno : ENOENT);
    return false;
  }
  return true;
}

namespace {

// Whether --save_model's file is one of the output set's (then it is published with it).
bool SavesModelIntoOutputDir() {
  namespace fs = std::filesystem;
  if (FLAGS_output_dir.empty() || FLAGS_save_model.empty()) return false;
  const fs::path path = FLAGS_save_model;
  const fs::path parent = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::error_code code;
  return fs::weakly_canonical(parent, code) == fs::weakly_canonical(FLAGS_output_dir, code);
}

}  // namespace

bool PrepareOutputs(std::string* error) {
  namespace fs = std::filesystem;
  // Everything is checked before anything is created, so bad input leaves nothing behind; the
  // output directory may hold --save_model's file.
  std::error_code code;
  const fs::path dir = FLAGS_output_dir;
  if (!dir.empty()) {
    if (fs::exists(dir, code) && !fs::is_directory(dir, code)) {
      *error = "--output_dir: cannot create the directory " + FLAGS_output_dir +
               ": a file is in the way";
      return false;
    }
    const fs::path absolute = fs::absolute(dir, code);
    fs::path existing = absolute;
    while (!fs::exists(existing, code) && existing.has_parent_path() &&
           existing.parent_path() != existing) {
      existing = existing.parent_path();
    }
    if (!fs::is_directory(existing, code) || access(existing.c_str(), W_OK | X_OK) != 0) {
      *error = "--output_dir: " +
               (existing == absolute
                    ? FLAGS_output_dir + " is not writable"
                    : "cannot create the directory " + FLAGS_output_dir + " in " +
                          existing.string()) +
               ": " + std::strerror(errno ? errno : EACCES);
      return false;
    }
  }
  const auto in_the_way = [&dir, &code](const std::string& name) {
    return fs::is_directory(fs::symlink_status(dir / name, code));
  };
  if (!dir.empty()) {
    for (const char* name : kOutputNames) {
      if (in_the_way(name)) {
        *error = "--output_dir: " + (dir / name).string() + " is a directory";
        return false;
      }
    }
    const fs::path store = dir / kOutputStore;
    if (fs::exists(fs::symlink_status(store, code)) && !in_the_way(kOutputStore)) {
      *error = "--output_dir: " + store.string() + " is not a directory";
      return false;
    }
  }
  if (!FLAGS_save_model.empty()) {
    // The output directory, checked above, may not exist yet: there only a directory in the
    // model's place, or a name the set has, is in the way.
    if (SavesModelIntoOutputDir()) {
      const std::string name = fs::path(FLAGS_save_model).filename().string();
      const bool taken = name == kOutputStore ||
                         std::find(std::begin(kOutputNames), std::end(kOutputNames), name) !=
                             std::end(kOutputNames);
      if (taken) {
        *error = "--save_model: " + name + " is one of --output_dir's own files";
        return false;
      }
      if (in_the_way(name)) {
        *error = "--save_model: " + FLAGS_save_model + " is a directory";
        return false;
      }
    } else if (!CheckWritableFile("save_model", FLAGS_save_model, error)) {
      return false;
    }
  }
  // The directory itself is created when the outputs are written (WriteAll).
  return true;
}

namespace {

std::string ClosedLoopText(const ClosedLoopReport& c, const SimulationOptions& simulation,
                           const LqrResult& lqr) {
  if (c.trajectories == 0) return "";
  std::ostringstream out;
  out << std::setprecision(3) << "closed loop from " << c.trajectories << " starts over "
      << simulation.horizon << " s\n"
      << "  converged          " << 100 * c.converged_fraction << "% (|x(T)| <= "
      << simulation.convergence_tolerance << "; LQR " << 100 * c.lqr_converged_fraction
      << "%)\n"
      << "  control violation  " << c.max_control_violation << "\n"
      << "  median |J - V|/V   " << c.median_cost_gap << "\n"
      << "  mean J / J_lqr     " << c.mean_cost_ratio_vs_lqr << "\n"
      << "  worse than LQR     " << c.worse_than_lqr << " starts";
  if (c.worse_than_lqr > 0 && c.max_excess_over_lqr > 0) {
    out << ", by at most " << c.max_excess_over_lqr << " of J_lqr";
  }
  out << "\n";
  if (c.step_capped > 0) {
    out << "  note               " << c.step_capped << " runs ended at the integrator's "
        << simulation.max_steps << " steps before the horizon, each judged where it stopped: "
           "shorten --horizon or loosen --ode_*_tolerance\n";
  }
  // Costs count x(T)^T P x(T) for what is left, so the gaps hold; "converged 0%" would not.
  if (c.converged_fraction == 0 && c.lqr_converged_fraction == 0 && lqr.success &&
      lqr.slowest_rate > 0) {
    out << "  note               neither closed loop came home within the horizon: 20 LQR "
           "time constants are "
        << RolloutHorizon(lqr) << " s (--horizon=0)\n";
  }
  return out.str();
}

// Local stability at the origin does not make the policy good everywhere: say so when closed-loop
// runs from the domain fail.
void WarnUnconverged(const ClosedLoopReport& c, const SimulationOptions& simulation) {
  if (c.trajectories > 0 && c.converged_fraction < 1) {
    const int failed = static_cast<int>(std::lround((1 - c.converged_fraction) * c.trajectories));
    std::cerr << "warning: " << failed << " of " << c.trajectories
              << " closed-loop runs did not converge (|x(T)| > " << simulation.convergence_tolerance
              << ")\n";
  }
}

}  // namespace

int ReportClosedLoop(const std::string& title, const MonteCarloResult& runs,
                     const SimulationOptions& simulation, const LqrResult& lqr, int num_states,
                     int num_controls) {
  std::cout << title << ": " << ClosedLoopText(runs.report, simulation, lqr);
  const std::vector<std::string> verdicts = ClosedLoopVerdicts(runs.report);
  for (const std::string& message : verdicts) std::cerr << "verdict: " << message << "\n";
  WarnUnconverged(runs.report, simulation);
  if (!FLAGS_output_dir.empty()) {
    std::string error;
    if (!PublishOutputSet(
            FLAGS_output_dir,
            {{"trajectories.csv", TrajectoriesCsv(runs, num_states, num_controls)},
             {"closed_loop.json", ClosedLoopJson(runs.report, simulation).dump(2) + "\n"}},
            &error)) {
      return Fail("--output_dir: " + error);
    }
    std::cout << "wrote 2 files to " << FLAGS_output_dir << "/\n";
  }
  return verdicts.empty() ? kSuccess : kClosedLoopContradicts;
}

std::string ClosedLoopFlagGiven() {
  for (const char* flag : kClosedLoopFlags) {
    // --mc_trajectories=0 asks for no runs, as it does in training.
    if (FlagGiven(flag) && !(std::strcmp(flag, "mc_trajectories") == 0 &&
                             FLAGS_mc_trajectories == 0)) {
      return flag;
    }
  }
  return "";
}

int Report(const RunRecord& r) {
  const SolverSummary& s = r.summary;
  const ValidationReport& v = r.assessment.validation;
  const StabilityReport& st = r.assessment.stability;
  const SolverOptions& o = r.options;
  std::ostringstream out;
  out << std::setprecision(3);
  const bool spline = r.model.is_spline();
  if (spline) {
    const Eigen::VectorXi& cells = r.model.grid().cells();
    out << "xtfc " << r.problem << ": spline basis, " << s.num_hidden << " coefficients (cells";
    for (int i = 0; i < cells.size(); ++i) out << (i > 0 ? " x " : " ") << cells[i];
    out << ", spacing " << o.model.spline_spacing << "), " << s.num_points << " points\n";
    out << "  set-up             " << s.warm_start_seconds << " s, from "
        << SplineStartToString(s.spline_start) << "\n";
  } else {
    out << "xtfc " << r.problem << ": " << s.num_hidden << " neurons ("
        << ActivationToString(o.model.activation) << ", slope " << o.model.slope << ", "
        << OriginConstraintToString(o.model.origin_constraint) << "), " << s.num_points << " "
        << SamplingToString(o.sampling) << " points\n";
    out << "  warm start " << WarmStartToString(o.warm_start) << "    " << s.warm_start_seconds
        << " s, cost " << s.warm_start_cost << "\n";
  }
  if (o.policy_iterations > 0 && !spline) {
    out << "  policy iteration   " << s.policy_iterations << " of " << o.policy_iterations
        << " steps, "
        << s.policy_iteration_seconds << " s, cost " << s.initial_cost << "\n";
  }
  if (!s.refined && !s.refinement_note.empty()) {
    out << "  refinement         skipped: " << s.refinement_note << "\n";
  } else if (s.refined) {
    const std::string method =
        o.ceres.minimizer_type == ceres::TRUST_REGION
            ? Lower(ceres::TrustRegionStrategyTypeToString(o.ceres.trust_region_strategy_type)) +
                  ", " + Lower(ceres::LinearSolverTypeToString(o.ceres.linear_solver_type))
            : Lower(ceres::LineSearchDirectionTypeToString(o.ceres.line_search_direction_type));
    out << "  refinement         " << s.refine_seconds << " s, "
        << s.iterations << " iterations (" << method << ", "
        << JacobianTypeToString(o.jacobian) << " Jacobian)\n"
        << "  cost               " << s.initial_cost << " -> " << s.final_cost << " ("
        << SolveOutcomeToString(s.outcome) << ")\n";
    if (!s.refinement_note.empty()) out << "  note               " << s.refinement_note << "\n";
    // Where Ceres' time went (linear solver, residuals, Jacobians), for comparing settings.
    VLOG(1) << s.ceres.FullReport();
  }
  out << "  total              " << s.total_seconds << " s\n";
  out << "validation on " << v.points << " held-out points\n";
  out << "  HJB residual       max " << v.max_abs_residual << ", rms " << v.rms_residual << "\n";
  out << "  V rounding         " << v.max_value_rounding << " (max |V| " << v.max_abs_value
      << ", max |beta| " << r.model.beta().cwiseAbs().maxCoeff() << ")\n";
  if (v.has_exact_value) {
    out << "  |V - V*|           max " << v.max_abs_value_error << ", rms " << v.rms_value_error
        << " (max |V*| " << v.max_abs_exact_value << ")\n";
  }
  if (v.has_exact_control) {
    out << "  |u - u*|           max " << v.max_abs_control_error << "\n";
  }
  out << "  closed loop at 0   max Re(eig) " << st.max_real_part;
  if (st.lqr_available) out << ", |Hess V/2 - P_lqr|/|P| " << st.hessian_mismatch;
  out << ": " << (st.stabilising ? "stabilising" : "NOT stabilising") << "\n";
  const ClosedLoopReport& c = r.assessment.closed_loop.report;
  out << ClosedLoopText(c, r.simulation, s.lqr);
  if (o.region.type == TrainingRegion::kTrajectories) {
    out << "training region      " << s.region_rounds << " solve(s), box [";
    for (int i = 0; i < s.training_lower.size(); ++i) {
      out << (i ? ", " : "") << s.training_lower[i] << " .. " << s.training_upper[i];
    }
    out << "], " << s.region_points << " trajectory points\n"
        << "  closed loop        " << s.region_trajectories << " runs from the boundary, "
        << s.region_states_outside << " states outside the box, " << s.region_diverged
        << " diverged, median |J - V|/V " << s.region_median_gap << "\n";
    if (!s.region_note.empty()) out << "  note               " << s.region_note << "\n";
  }
  if (o.rollouts.starts > 0 && s.rollout_trajectories == 0) {
    out << "rollout fit          " << s.rollout_note << "\n";
  } else if (o.rollouts.starts > 0) {
    out << "rollout fit          " << s.rollout_fits << " fit(s) kept, " << s.rollout_points
        << " values from " << s.rollout_trajectories << " runs (" << s.rollout_unsettled
        << " unsettled), " << s.rollout_seconds << " s simulating\n"
        << "  |J - V(x0)|/J      median " << s.rollout_initial_median_gap << " -> "
        << s.rollout_median_gap << ", max " << s.rollout_initial_max_gap << " -> "
        << s.rollout_max_gap << "\n";
    if (!s.rollout_note.empty()) out << "  note               " << s.rollout_note << "\n";
  }
  out << "sublevel set         V <= " << r.assessment.sublevel.level << " inside the domain: "
      << 100 * r.assessment.sublevel.domain_fraction << "% of it";
  if (r.assessment.sublevel.not_decreasing > 0) {
    out << " (V does not decrease at " << r.assessment.sublevel.not_decreasing << " of its points)";
  }
  out << "\n";
  const VerificationSummary& f = r.assessment.verification.summary;
  if (f.starts > 0) {
    out << "verification against trajectory optimisation, " << f.starts << " starts, "
        << f.seconds << " s\n"
        << VerificationStatistics(r.assessment.verification);
    if (r.basis_fit) out << BasisFitText(*r.basis_fit);
  }
  std::cout << out.str();
  const Verdict verdict = Judge(r);
  for (const std::string& message : verdict.messages) {
    std::cerr << "verdict: " << message << "\n";
  }
  // A V whose weights cancel is noise at the rounding level, whatever the fit's residual says.
  if (v.max_value_rounding > kRoundingWarning * v.max_abs_value) {
    std::cerr << std::setprecision(3) << "warning: V carries rounding near "
              << v.max_value_rounding << " (max |V| " << v.max_abs_value << "): the fit's weights "
              << "cancel (max |beta| " << r.model.beta().cwiseAbs().maxCoeff()
              << "); --regularization bounds them\n";
  }
  WarnUnconverged(c, r.simulation);

  // One set, the saved model included when it is saved into the output directory, published in
  // one step. A model saved elsewhere is its own file, renamed into place before the set.
  std::vector<std::pair<std::string, std::string>> files;
  if (!FLAGS_output_dir.empty()) {
    files = {{"loss_history.csv", LossHistoryCsv(s)}, {"value_grid.csv", ValueGridCsv(r)}};
    if (r.assessment.closed_loop.report.trajectories > 0) {
      files.push_back({"trajectories.csv", TrajectoriesCsv(r.assessment.closed_loop,
                                                           r.num_states, r.num_controls)});
    }
    if (r.verify_starts.rows() > 0) {
      files.push_back({"verification.csv", VerificationCsv(r.assessment.verification, r.num_states)});
    }
    files.push_back({"summary.json", SummaryJson(r)});
  }
  const size_t outputs = files.size();
  std::string error;
  if (!FLAGS_save_model.empty()) {
    SavedModel saved;
    saved.problem = r.problem;
    saved.problem_parameters = r.parameters;
    saved.training_settings = TrainingSettings();
    saved.domain_lower = r.domain_lower;
    saved.domain_upper = r.domain_upper;
    saved.training_lower = s.training_lower;
    saved.training_upper = s.training_upper;
    saved.num_controls = r.num_controls;
    saved.model = r.model;
    if (SavesModelIntoOutputDir()) {
      files.push_back({std::filesystem::path(FLAGS_save_model).filename().string(), ModelText(saved)});
    } else if (!WriteAll({{FLAGS_save_model, ModelText(saved)}}, &error)) {
      return Fail("--save_model: " + error);
    }
  }
  if (!files.empty() && !PublishOutputSet(FLAGS_output_dir, files, &error)) {
    return Fail("--output_dir: " + error);
  }
  if (outputs > 0) std::cout << "wrote " << outputs << " files to " << FLAGS_output_dir << "/\n";
  if (!FLAGS_save_model.empty()) std::cout << "saved the model to " << FLAGS_save_model << "\n";
  return verdict.code;
}

}  // namespace xtfc::cli
