// xtfc_verify: checks a saved model against trajectory optimisation, where no closed form can.
//
//   xtfc_verify --model=model.json [--num_starts=44 | --starts=states.csv] [--output_dir=DIR]
//               [--basis_fit [--basis_sizes=N1,N2,...]]
//
// For each start: J_opt by direct multiple shooting (trajectory_optimization.h, with its own
// error estimate), V(x0), and the realised costs of the learned and the limited LQR closed
// loops (verification.h). Prints the statistics; --output_dir gets verification.csv (per start)
// and verification.json (the statistics; with --basis_fit also the model's features refitted to
// J_opt, verification.h's FitBasisToOptimum, and fresh bases of --basis_sizes neurons). Exit
// codes: 0 verified and consistent; 1 bad input; 2 the optimiser failed at some start; 5 V is off
// the optimum (median |V - J_opt| / J_opt above --cost_gap_tolerance) or the learned closed loop
// does worse than the limited LQR somewhere.

#include <filesystem>
#include <iomanip>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

#include "gflags/gflags.h"
#include "xtfc/cli.h"
#include "problems/saved_model_tool.h"

DECLARE_string(model);
DEFINE_string(starts, "", "CSV file of starts, one per row (header optional); default: "
                          "--num_starts points spread over the model's domain, corners first.");
DEFINE_int32(num_starts, 44, "Starts spread over the domain when --starts is not given.");
DEFINE_int32(threads, 2, "Starts verified at once (results do not depend on it).");
DEFINE_double(tolerance, xtfc::TrajectoryOptimizerOptions().tolerance,
              "Relative change of J_opt at which mesh refinement and horizon doubling stop.");
DECLARE_string(output_dir);
DECLARE_uint64(seed);
DECLARE_double(cost_gap_tolerance);
DECLARE_bool(verify_learned_guess);
DECLARE_int32(verify_neighbours);

namespace xtfc::cli {
namespace {

// As many starts as a driver's --verify_starts allows.
constexpr int kMaxStarts = 100000;

template <typename Problem>
int VerifyModel(const Problem& problem, const SavedModel& saved) {
  constexpr int n = Problem::kNumStates;
  std::string error;
  PointMatrix starts;
  if (!FLAGS_starts.empty()) {
    if (FlagGiven("num_starts")) return Fail("--num_starts: not with --starts, which lists them");
    std::vector<std::string> names;
    if (!ReadStates("starts", FLAGS_starts, n, &starts, &names, &error)) return Fail(error);
    if (starts.rows() > kMaxStarts) {
      return Fail("--starts: " + std::to_string(starts.rows()) + " rows, over " +
                  std::to_string(kMaxStarts));
    }
    const Policy<Problem> policy(problem, saved.model);
    for (int r = 0; r < starts.rows(); ++r) {
      if (starts.row(r).isZero(0)) {
        // J_opt = V = 0 there: no relative error is defined.
        return Fail("--starts: row " + std::to_string(r + 1) +
                    " is the origin, the equilibrium; give starts away from it");
      }
      const std::string why =
          StartError(problem, &policy, saved.training_lower, saved.training_upper,
                     "the model's training box", starts.row(r).data());
      if (!why.empty()) return Fail("--starts: row " + std::to_string(r + 1) + ": " + why);
    }
  } else {
    if (FLAGS_num_starts < 1 || FLAGS_num_starts > kMaxStarts) {
      return Fail("--num_starts: must be in [1, " + std::to_string(kMaxStarts) + "], got " +
                  std::to_string(FLAGS_num_starts));
    }
    starts = SpreadPoints(saved.domain_lower, saved.domain_upper, FLAGS_num_starts,
                          DeriveSeed(FLAGS_seed, 8));
  }
  WarnOutsideTrainingBox(saved, starts);
  VerificationOptions options;
  options.num_threads = FLAGS_threads;
  options.optimizer.tolerance = FLAGS_tolerance;
  options.learned_guess = FLAGS_verify_learned_guess;
  options.neighbours = FLAGS_verify_neighbours;
  if (!options.IsValid(&error)) {
    const char* flag = error.rfind("num_threads", 0) == 0  ? "--threads: "
                       : error.rfind("neighbours", 0) == 0 ? "--verify_neighbours: "
                                                           : "--tolerance: ";
    return Fail(flag + error);
  }
  if (!(std::isfinite(FLAGS_cost_gap_tolerance) && FLAGS_cost_gap_tolerance > 0)) {
    return Fail("--cost_gap_tolerance: must be positive and finite");
  }
  if (!BasisFitFromFlags(starts.rows(), &error)) return Fail(error);
  if (!PrepareOutputs(&error)) return Fail(error);

  const VerificationReport report = Verify(problem, saved.model, starts, options);
  return ReportVerification("xtfc_verify " + saved.problem, report, options, n, &saved);
}

// The drivers' names for what xtfc_verify's own flags set.
constexpr std::pair<const char*, const char*> kDriverFlags[] = {
    {"verify_starts", "--num_starts or --starts"},
    {"verify_threads", "--threads"},
    {"verify_tolerance", "--tolerance"}};

int ToolMain() {
  std::string error;
  if (!RejectExportFlags(&error, "xtfc_verify") || !RejectClosedLoopFlags("xtfc_verify", &error)) {
    return Fail(error);
  }
  for (const auto& [flag, own] : kDriverFlags) {
    if (FlagGiven(flag)) {
      return Fail(std::string("--") + flag + ": a driver's flag; xtfc_verify's is " + own);
    }
  }
  return RunOnSavedModel(FLAGS_model, [](const auto& problem, const SavedModel& saved) {
    return VerifyModel(problem, saved);
  });
}

}  // namespace
}  // namespace xtfc::cli

int main(int argc, char** argv) {
  xtfc::cli::Init(
      "Checks a saved xtfc model against trajectory optimisation: J_opt, V, and the learned and "
      "LQR closed loops' costs at each start.\nUsage: xtfc_verify --model=model.json "
      "[--num_starts=44 | --starts=states.csv] [--output_dir=DIR]",
      &argc, &argv);
  return xtfc::cli::ToolMain();
}
