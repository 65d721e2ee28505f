// End-to-end tests of the drivers: the executables as a user runs them.
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iomanip>
#include <limits>
#include <map>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "problems/nonlinear.h"
#include "xtfc/model_io.h"
#include "xtfc/policy.h"
#include "xtfc/solver.h"

namespace {

namespace fs = std::filesystem;

struct Result {
  int code = -1;
  std::string out;
  std::string err;
};

std::string Slurp(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

class DriverTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("xtfc_driver_test_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  Result Run(const std::string& binary, const std::string& args) {
    const fs::path out = dir_ / "stdout", err = dir_ / "stderr";
    const std::string command = binary + " " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(command.c_str());
    Result r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = Slurp(out);
    r.err = Slurp(err);
    return r;
  }

  fs::path dir_;
};

TEST_F(DriverTest, DoubleIntegratorDefaultsWriteEveryOutput) {
  const fs::path out = dir_ / "run";
  const Result r = Run(XTFC_DOUBLE_INTEGRATOR, "--output_dir=" + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("stabilising"), std::string::npos);
  const nlohmann::json j = nlohmann::json::parse(Slurp(out / "summary.json"));
  EXPECT_EQ(j["problem"], "double_integrator");
  // The issue's targets (measured: 4e-12 and 2e-11).
  EXPECT_LE(j["validation"]["max_abs_value_error"].get<double>(), 1e-6);
  EXPECT_LE(j["validation"]["max_abs_control_error"].get<double>(), 1e-5);
  EXPECT_EQ(j["validation"]["points"], 101 * 101);
  for (const char* key : {"warm_start", "refine", "total"}) EXPECT_TRUE(j["timing_s"].contains(key));
  for (const char* key : {"initial_cost", "final_cost", "iterations", "termination", "minimizer",
                          "linear_solver", "jacobian"}) {
    EXPECT_TRUE(j["solver"].contains(key)) << key;
  }
  EXPECT_EQ(j["solver"]["minimizer"], "trust_region");
  EXPECT_EQ(j["solver"]["linear_solver"], "dense_normal_cholesky");
  EXPECT_EQ(j["solver"]["preconditioner"], "identity");
  // Policy iteration met the residual tolerance, so Ceres was not run (nor whitened).
  EXPECT_EQ(j["solver"]["termination"], "converged_before_refinement");
  EXPECT_FALSE(j["solver"]["whitened"].get<bool>());
  EXPECT_TRUE(j["solver"]["whitening_floor"].is_null());
  EXPECT_TRUE(j["settings"]["whiten"].get<bool>());
  EXPECT_EQ(j["solver"]["jacobian"], "structured");
  EXPECT_TRUE(j["stability"]["stabilising"].get<bool>());
  // Every flag is recorded, and the drivers' defaults are the library's.
  const xtfc::SolverOptions defaults;
  const auto& s = j["settings"];
  EXPECT_EQ(s["num_hidden"], defaults.model.num_hidden);
  EXPECT_EQ(s["num_points"], defaults.num_points);
  EXPECT_EQ(s["weight_scale"], defaults.model.weight_scale);
  EXPECT_EQ(s["bias_scale"], defaults.model.bias_scale);
  EXPECT_EQ(s["max_num_iterations"], defaults.ceres.max_num_iterations);
  EXPECT_EQ(s["warm_start"], xtfc::WarmStartToString(defaults.warm_start));
  for (const char* flag : {"seed", "minimizer", "linear_solver", "trust_region_strategy",
                           "line_search_direction", "num_threads", "output_dir"}) {
    EXPECT_TRUE(s.contains(flag)) << flag;
  }
  // The problem as it ran, typed through its declaration, beside the shared parameters.
  const auto& p = j["problem_parameters"];
  EXPECT_EQ(p["state_weight"], "0.5");
  EXPECT_EQ(p["domain_lower"], "-1,-1");
  EXPECT_EQ(p["control_weight"], "0.5");
  EXPECT_EQ(p["control_limit"], "none");
  EXPECT_FALSE(p.contains("u_max"));
  EXPECT_FALSE(s.contains("state_weight"));

  const std::string history = Slurp(out / "loss_history.csv");
  // Ceres was skipped (see above): the header alone.
  EXPECT_EQ(history,
            "iteration,cost,gradient_norm,seconds,iteration_seconds,linear_solver_iterations\n");
  const std::string grid = Slurp(out / "value_grid.csv");
  EXPECT_EQ(grid.rfind("x1,x2,V,V_exact,abs_error,residual\n", 0), 0u);
  EXPECT_EQ(std::count(grid.begin(), grid.end(), '\n'), 101 * 101 + 1);
  EXPECT_TRUE(fs::exists(out / "trajectories.csv"));
  // Nothing but the four outputs and the store that holds their one published set: no
  // temporaries left behind.
  EXPECT_EQ(std::distance(fs::directory_iterator(out), fs::directory_iterator()), 5);
  EXPECT_EQ(std::distance(fs::directory_iterator(out / ".xtfc"), fs::directory_iterator()), 2);
  EXPECT_EQ(fs::read_symlink(out / "summary.json"), fs::path(".xtfc/current/summary.json"));
}

// One row per Ceres iteration, with that iteration's own time and CG iterations.
TEST_F(DriverTest, CgnrRefinementRecordsHistoryAndWhiteningFloor) {
  const fs::path out = dir_ / "run";
  const Result r = Run(XTFC_DOUBLE_INTEGRATOR, "--policy_iterations=0 --linear_solver=cgnr "
                                               "--origin_constraint=value_and_gradient "
                                               "--output_dir=" + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(Slurp(out / "summary.json"));
  const int iterations = j["solver"]["iterations"].get<int>();
  ASSERT_GE(iterations, 1);
  // CGNR runs on the whitening raised to --whitening_floor.
  EXPECT_TRUE(j["solver"]["whitened"].get<bool>());
  EXPECT_EQ(j["solver"]["whitening_floor"].get<double>(), xtfc::SolverOptions().whitening_floor);
  std::istringstream history(Slurp(out / "loss_history.csv"));
  std::string line;
  std::getline(history, line);
  EXPECT_EQ(line, "iteration,cost,gradient_norm,seconds,iteration_seconds,linear_solver_iterations");
  int rows = 0;
  double previous_cost = std::numeric_limits<double>::infinity();
  while (std::getline(history, line)) {
    std::vector<double> v;
    std::istringstream fields(line);
    for (std::string field; std::getline(fields, field, ',');) v.push_back(std::stod(field));
    ASSERT_EQ(v.size(), 6u) << line;
    EXPECT_EQ(v[0], rows);
    EXPECT_LE(v[1], previous_cost);  // the cost of the last accepted point
    previous_cost = v[1];
    EXPECT_GE(v[4], 0.0);
    EXPECT_LE(v[4], v[3] + 1e-9);  // one iteration takes no longer than all so far
    if (rows == 0) {
      EXPECT_EQ(v[5], 0);
    } else {
      EXPECT_GE(v[5], 1);  // CGNR took at least one CG step
    }
    ++rows;
  }
  EXPECT_EQ(rows, iterations + 1);

  // A direct solver keeps the policy-iteration floor (--damping_floor).
  const Result direct = Run(XTFC_DOUBLE_INTEGRATOR,
                            "--policy_iterations=0 --origin_constraint=value_and_gradient "
                            "--output_dir=" + (dir_ / "direct").string());
  ASSERT_EQ(direct.code, 0) << direct.err;
  const nlohmann::json d = nlohmann::json::parse(Slurp(dir_ / "direct" / "summary.json"));
  EXPECT_EQ(d["solver"]["whitening_floor"].get<double>(),
            xtfc::SolverOptions().damping_floor);
}

// --v=1 adds Ceres' full report (where its time went) to the log.
TEST_F(DriverTest, VerboseLogHasCeresFullReport) {
  const Result r = Run(XTFC_DOUBLE_INTEGRATOR, "--policy_iterations=0 --v=1 --logtostderr "
                                               "--origin_constraint=value_and_gradient");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("Time (in seconds)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("Linear solver"), std::string::npos);
  const Result quiet = Run(XTFC_DOUBLE_INTEGRATOR,
                           "--policy_iterations=0 --origin_constraint=value_and_gradient");
  ASSERT_EQ(quiet.code, 0) << quiet.err;
  EXPECT_EQ(quiet.err.find("Time (in seconds)"), std::string::npos);
}

TEST_F(DriverTest, NonlinearDefaultsReachTheTargets) {
  const Result r = Run(XTFC_NONLINEAR, "--output_dir=" + (dir_ / "run").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(Slurp(dir_ / "run" / "summary.json"));
  // The issue's targets (measured: 1e-12 and 5e-12).
  EXPECT_LE(j["validation"]["max_abs_value_error"].get<double>(), 1e-8);
  EXPECT_LE(j["validation"]["max_abs_control_error"].get<double>(), 1e-7);
}

TEST_F(DriverTest, NoExactSolutionGivesNulls) {
  // R = 2 breaks Problem 2's closed form: the errors against V* are unknown, not zero.
  const Result r = Run(XTFC_NONLINEAR, "--control_weight=2 --max_num_iterations=3 --output_dir=" +
                                           (dir_ / "run").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(Slurp(dir_ / "run" / "summary.json"));
  EXPECT_TRUE(j["validation"]["max_abs_value_error"].is_null());
  EXPECT_TRUE(j["validation"]["max_abs_control_error"].is_null());
  EXPECT_GT(j["validation"]["max_abs_residual"].get<double>(), 0);
}

TEST_F(DriverTest, NonStabilisingResultIsReported) {
  const Result r = Run(XTFC_DOUBLE_INTEGRATOR,
                         "--warm_start=none --origin_constraint=value_and_gradient");
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("not the stabilising solution"), std::string::npos) << r.err;
}

// Each bad input: exit 1, one line on stderr naming the flag, no output files.
TEST_F(DriverTest, BadInputFailsCleanly) {
  const struct {
    const char* args;
    const char* expect;
  } cases[] = {
      {"--activation=relu", "--activation"},
      {"--origin_constraint=none", "--origin_constraint"},
      {"--sampling=latin", "--sampling"},
      {"--warm_start=random", "--warm_start"},
      {"--jacobian=numeric", "--jacobian"},
      {"--minimizer=newton", "--minimizer"},
      {"--trust_region_strategy=cauchy", "--trust_region_strategy"},
      {"--linear_solver=magic", "--linear_solver"},
      {"--dense_linear_algebra_library=mkl", "--dense_linear_algebra_library"},
      {"--preconditioner=ilu", "--preconditioner"},
      // Ceres aborts on these with CGNR (exit 134): they are refused before it runs.
      {"--linear_solver=cgnr --preconditioner=schur_jacobi", "--preconditioner"},
      {"--linear_solver=cgnr --preconditioner=cluster_tridiagonal", "--preconditioner"},
      {"--linear_solver=cgnr --preconditioner=subset", "--preconditioner"},
      {"--eta=0", "--eta"},
      {"--eta=nan", "--eta"},
      {"--max_linear_solver_iterations=0", "--max_linear_solver_iterations"},
      {"--whitening_floor=-1e-20", "--whitening_floor"},
      {"--whitening_floor=1", "--whitening_floor"},
      {"--whitening_floor=nan", "--whitening_floor"},
      {"--line_search_direction=adam", "--line_search_direction"},
      {"--weight_scale=-1", "--weight_scale"},
      {"--num_hidden=-3", "--num_hidden"},
      {"--num_points=-1", "--num_points"},
      {"--slope=0", "--slope"},
      {"--domain_lower=1,-1", "--domain_lower"},
      {"--domain_upper=1,x", "--domain_upper"},
      {"--domain_lower=-1", "--domain_lower"},
      {"--control_weight=-1", "--control_weight"},
      {"--control_weight=0", "--control_weight"},
      {"--control_weight=1,2", "--control_weight"},
      {"--function_tolerance=nan", "--function_tolerance"},
      {"--gradient_tolerance=-1", "--gradient_tolerance"},
      {"--parameter_tolerance=-1e-3", "--parameter_tolerance"},
      {"--regularization=-1", "--regularization"},
      {"--regularization=nan", "--regularization"},
      {"--warm_start_regularization=-1", "--warm_start_regularization"},
      {"--max_num_iterations=-1", "--max_num_iterations"},
      {"--num_threads=0", "--num_threads"},
      {"--state_weight=-2", "--state_weight"},
      {"--u_max=-1", "--u_min/--u_max"},
      {"--control_limit=box", "--control_limit"},
      {"--control_limit=tanh", "--control_limit"},
      {"--x0=1", "--x0"},
      {"--mc_trajectories=-1", "--mc_trajectories"},
      {"--horizon=-1", "--horizon"},
      {"--ode_abs_tolerance=-1", "--ode_abs_tolerance"},
      {"--save_model=/no/such/dir/m.json", "--save_model"},
      {"--training_region=box", "--training_region"},
      {"--region_rounds=0", "--region_rounds"},
      {"--region_point_share=0", "--region_point_share"},
      {"--verify_starts=-1", "--verify_starts"},
      {"--verify_starts=2 --verify_threads=0", "--verify_threads"},
      {"--verify_starts=2 --verify_tolerance=0", "--verify_tolerance"},
      {"--verify_starts=2 --verify_neighbours=-1", "--verify_neighbours: neighbours must be"},
      // Verification settings without a verification are a mistake, not a no-op.
      {"--verify_neighbours=2", "--verify_neighbours: sets the verification"},
      {"--verify_learned_guess=false", "--verify_learned_guess: sets the verification"},
      {"--x0=0,0", "--x0: the origin is the equilibrium"},
      {"--x0=1e308,1e308", "--x0: the running cost r(x) is not finite there"},
      {"--x0=1e20,0", "--x0: it lies 1e+20 half widths outside the domain (at most 10)"},
      {"--ode_abs_tolerance=1e-300", "--ode_abs_tolerance: must be in [1e-15, 1]"},
      {"--output_step=nan", "--output_step: must be a non-negative number"},
      // Every run is kept at every output step: 3 x 11 x 1e7 samples.
      {"--horizon=10 --output_step=1e-6 --mc_trajectories=10",
       "--output_step: 1e-06 over a horizon of 10 s from 11 starts records about 3.3e+08"},
      {"--fit_tolerance=0", "--fit_tolerance"},
      {"--cost_gap_tolerance=nan", "--cost_gap_tolerance"},
      {"--stall_tolerance=-1", "--stall_tolerance"},
      {"--residual_weighting=inverse", "--residual_weighting: unknown value"},
      {"--mc_trajectories=2147483647", "--mc_trajectories"},
      {"--num_hidden=1000000000", "--num_points/--num_hidden: 400 x 1000000000 needs about"},
      {"--num_points=2147483647", "--num_points/--num_hidden"},
      // 4 GB without the rollout fit's data rows; they join the policy-iteration QR's matrix.
      {"--num_hidden=20000 --rollout_starts=100000",
       "--num_points/--num_hidden: 400 x 20000 needs about 724 GB with the rollout fit's 1200000 "
       "data rows"},
      {"--ode_rel_tolerance=1e-300", "--ode_rel_tolerance: must be in [1e-15, 1]"},
      {"--domain_lower=-1,-1,", "--domain_lower: empty value"},
      {"stray", "unexpected argument 'stray'"},
      {"--rollout_starts=-1", "--rollout_starts"},
      {"--rollout_weight=0", "--rollout_weight"},
      {"--rollout_rounds=11", "--rollout_rounds"},
      {"--rollout_threads=0", "--rollout_threads"},
      {"--rollout_tolerance=1", "--rollout_tolerance"},
      {"--cgnr_from_neurons=-1", "--cgnr_from_neurons"},
      {"--basis=splines", "--basis: unknown value 'splines' (choices: neurons, spline)"},
      {"--basis=spline --spline_spacing=-1", "--spline_spacing must be positive"},
      {"--basis=spline --spline_points_per_cell=0", "--spline_points_per_cell"},
      {"--basis=spline --spline_weight_exponent=nan", "--spline_weight_exponent"},
      {"--basis=spline --origin_constraint=value",
       "--basis: spline needs origin_constraint value_gradient_hessian"},
      {"--basis=spline --spline_spacing=1e-5",
       "--spline_spacing: the grid over the training box would have 40001200009 coefficients"},
      // Another problem's parameters are not flags of this driver, even at their defaults.
      {"--mass=-5", "--mass: unknown flag"},
      {"--mass=1", "--mass: unknown flag"},
      {"--inertia=1,0,0,0,2,0,0,0,3", "--inertia: unknown flag"},
      {"--state_weight=0", "--state_weight: must be positive and finite"},
      {"--state_weight=abc", "--state_weight: 'abc' is not a number"},
      {"--state_weight=1,2", "--state_weight: expected 1 value, got 2"},
      // gflags' own parse errors, in the drivers' one-line form.
      {"--no_such_flag=1", "--no_such_flag: unknown flag"},
      {"--nonum_hidden", "--nonum_hidden: unknown flag"},
      {"--num_hidden=abc", "--num_hidden: 'abc' is not a valid int32"},
      {"--num_hidden=1e9", "--num_hidden: '1e9' is not a valid int32"},
      {"--whiten=maybe", "--whiten: 'maybe' is not a valid bool"},
      {"--horizon=", "--horizon: '' is not a valid double"},
      // What the solve would refuse is refused before it: exit 1, no output directory.
      {"--control_weight=1e-300",
       "--origin_constraint: value_gradient_hessian needs the LQR solution"},
      {"--control_weight=1e-300 --origin_constraint=value_and_gradient",
       "--warm_start: lqr needs the LQR solution"},
      {"--num_points=1 --warm_start_regularization=0",
       "--warm_start_regularization: must be positive with fewer collocation points (1)"},
      {"--domain_lower=-1e-300,-1e-300 --domain_upper=1e-300,1e-300",
       "--domain_lower/--domain_upper: the running cost r(x) is 0 at every collocation point"},
  };
  const fs::path out = dir_ / "never";
  for (const auto& c : cases) {
    const Result r = Run(XTFC_DOUBLE_INTEGRATOR,
                         std::string(c.args) + " --output_dir=" + out.string());
    EXPECT_EQ(r.code, 1) << c.args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << c.args << ": " << r.err;
    EXPECT_EQ(r.err.rfind("error: " + std::string(c.expect), 0), 0u) << c.args << ": " << r.err;
    EXPECT_FALSE(fs::exists(out)) << c.args;
  }
}

TEST_F(DriverTest, UnwritableOutputDirectory) {
  std::ofstream(dir_ / "file") << "x";
  Result r = Run(XTFC_NONLINEAR, "--output_dir=" + (dir_ / "file").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err.rfind("error: --output_dir", 0), 0u) << r.err;
  r = Run(XTFC_NONLINEAR, "--output_dir=" + (dir_ / "file" / "deeper").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err.rfind("error: --output_dir", 0), 0u) << r.err;
  // What the set would be published over: a directory in an output's place, the store taken by a
  // file, a model named like one of the set's files. Refused before any work; nothing created.
  fs::create_directories(dir_ / "taken" / "summary.json");
  r = Run(XTFC_NONLINEAR, "--output_dir=" + (dir_ / "taken").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("summary.json is a directory"), std::string::npos) << r.err;
  fs::create_directories(dir_ / "store");
  std::ofstream(dir_ / "store" / ".xtfc") << "x";
  r = Run(XTFC_NONLINEAR, "--output_dir=" + (dir_ / "store").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find(".xtfc is not a directory"), std::string::npos) << r.err;
  r = Run(XTFC_NONLINEAR, "--output_dir=" + (dir_ / "new").string() +
                              " --save_model=" + (dir_ / "new" / "value_grid.csv").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err, "error: --save_model: value_grid.csv is one of --output_dir's own files\n");
  EXPECT_FALSE(fs::exists(dir_ / "new"));
  if (geteuid() != 0) {  // root writes anywhere
    fs::create_directories(dir_ / "locked");
    fs::permissions(dir_ / "locked", fs::perms::owner_read | fs::perms::owner_exec);
    r = Run(XTFC_NONLINEAR, "--output_dir=" + (dir_ / "locked").string());
    EXPECT_EQ(r.code, 1);
  }
}

nlohmann::json Summary(const fs::path& dir) {
  return nlohmann::json::parse(Slurp(dir / "summary.json"));
}

// A CSV without its timing columns (headers ending in "seconds"), which differ from run to run.
std::string WithoutTimings(const std::string& csv) {
  std::istringstream in(csv);
  std::string line, out;
  std::vector<bool> timing;
  while (std::getline(in, line)) {
    std::istringstream cells(line);
    std::string cell;
    for (size_t k = 0; std::getline(cells, cell, ','); ++k) {
      if (timing.size() <= k) timing.push_back(cell.size() >= 7 &&
                                               cell.compare(cell.size() - 7, 7, "seconds") == 0);
      if (!timing[k]) out += cell + ",";
    }
    out += "\n";
  }
  return out;
}

// What a reader of an output directory sees, the store aside: each file's name and what tells
// one run's file from another's (a CSV without its timings, summary.json's seed, a model as it
// is). A link that leads nowhere is no file.
std::map<std::string, std::string> VisibleFiles(const fs::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (name == ".xtfc" || !fs::exists(entry.path())) continue;
    const std::string text = Slurp(entry.path());
    if (name == "summary.json") {
      files[name] = nlohmann::json::parse(text)["settings"]["seed"].dump();
    } else if (entry.path().extension() == ".csv") {
      files[name] = WithoutTimings(text);
    } else {
      files[name] = text;
    }
  }
  return files;
}

// Run B publishes into a directory that holds run A's set, its model included; B writes one more
// file and has another seed. Killed at each step that changes the directory (found by tracing a
// whole run of B), it leaves A's set or B's, never a mix, and the next run removes what the
// killed one left. The same from A's set as plain files (a directory an older xtfc wrote), with
// an output B does not write, which must go with A's set.
TEST_F(DriverTest, KilledRunLeavesOneWholeSet) {
  const fs::path out = dir_ / "out", pristine = dir_ / "a";
  // The gradient constraint makes the seed matter (the Hessian one gives beta = 0 at any seed).
  const std::string small = " --num_hidden=20 --num_points=100 --max_num_iterations=20 "
                            "--mc_trajectories=1 --policy_iterations=0 --rollout_starts=0 "
                            "--training_region=domain "
                            "--origin_constraint=value_and_gradient ";
  const auto args = [&small](const fs::path& d, const std::string& more) {
    return small + more + " --output_dir=" + d.string() + " --save_model=" +
           (d / "model.json").string();
  };
  ASSERT_EQ(Run(XTFC_DOUBLE_INTEGRATOR, args(pristine, "--seed=1")).code, 0);
  const std::string run_b = args(out, "--seed=2 --verify_starts=2");
  const auto a = VisibleFiles(pristine);
  ASSERT_EQ(a.size(), 5u);
  // The same set as an older xtfc wrote it, plain files, with one output B does not write.
  const fs::path legacy = dir_ / "legacy";
  fs::create_directories(legacy);
  for (const auto& entry : fs::directory_iterator(pristine)) {
    if (entry.path().filename() != ".xtfc") fs::copy_file(entry.path(), legacy / entry.path().filename());
  }
  std::ofstream(legacy / "verification.json") << "{}\n";
  auto a_legacy = a;
  a_legacy["verification.json"] = "{}\n";

  const std::string calls =
      "mkdir,mkdirat,rename,renameat,renameat2,link,linkat,symlink,symlinkat,unlink,unlinkat,rmdir";
  for (const auto& [from, before] : {std::pair{pristine, a}, std::pair{legacy, a_legacy}}) {
    const auto restore = [&out, from = from] {
      fs::remove_all(out);
      fs::copy(from, out, fs::copy_options::recursive | fs::copy_options::copy_symlinks);
    };
    // B traced whole: the steps, each as (system call, its count so far).
    restore();
    const fs::path trace = dir_ / "trace";
    Result r = Run("strace", "-qq -o " + trace.string() + " -e trace=" + calls + " " +
                                 XTFC_DOUBLE_INTEGRATOR + " " + run_b);
    ASSERT_EQ(r.code, 0) << r.err;
    const auto b = VisibleFiles(out);
    ASSERT_EQ(b.size(), 6u) << from;
    for (const char* name : {"value_grid.csv", "trajectories.csv", "model.json", "summary.json"}) {
      ASSERT_TRUE(before.at(name) != b.at(name)) << name << " does not tell A from B";
    }
    std::vector<std::pair<std::string, int>> steps;
    std::map<std::string, int> seen;
    std::ifstream lines(trace);
    for (std::string line; std::getline(lines, line);) {
      const size_t paren = line.find('(');
      if (paren == std::string::npos || line.rfind("+++", 0) == 0 || line.rfind("---", 0) == 0) {
        continue;
      }
      const std::string call = line.substr(0, paren);
      steps.push_back({call, ++seen[call]});
    }
    ASSERT_GE(steps.size(), 8u);

    for (const auto& [call, count] : steps) {
      const std::string at = from.filename().string() + ", " + call + " #" + std::to_string(count);
      restore();
      r = Run("strace", "-qq -o /dev/null -e inject=" + call +
                            ":signal=KILL:when=" + std::to_string(count) + " " +
                            XTFC_DOUBLE_INTEGRATOR + " " + run_b);
      ASSERT_NE(r.code, 0) << "not killed at " << at;
      const auto seen_now = VisibleFiles(out);
      EXPECT_TRUE(seen_now == before || seen_now == b) << "killed at " << at << ": a mixed set";
      // Whatever the kill left, the next run publishes its whole set and leaves one run stored.
      ASSERT_EQ(Run(XTFC_DOUBLE_INTEGRATOR, run_b).code, 0) << at;
      EXPECT_TRUE(VisibleFiles(out) == b) << at;
      EXPECT_EQ(std::distance(fs::directory_iterator(out / ".xtfc"), fs::directory_iterator()), 2)
          << "leftovers after a kill at " << at;
    }
  }
}

// The paper's Problem 3 with the driver's defaults: every one of the 200 Monte Carlo starts (and
// --x0) converges, the torque limit holds, and the learned policy costs no more than the
// saturated LQR policy on average.
TEST_F(DriverTest, PendulumClosedLoop) {
  const Result r = Run(XTFC_PENDULUM, "--output_dir=" + (dir_ / "run").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json c = Summary(dir_ / "run")["closed_loop"];
  EXPECT_EQ(c["trajectories"], 201);
  EXPECT_EQ(c["converged_fraction"].get<double>(), 1.0);
  EXPECT_LE(c["max_control_violation"].get<double>(), 0.0);
  EXPECT_LE(c["mean_cost_ratio_vs_lqr"].get<double>(), 1.0);
  // Realised cost against the learned V (measured 9e-5).
  EXPECT_LT(c["median_cost_gap"].get<double>(), 1e-2);
  const std::string t = Slurp(dir_ / "run" / "trajectories.csv");
  EXPECT_EQ(t.rfind("id,t,x1,x2,u1,cost,policy\n", 0), 0u);
  EXPECT_NE(t.find(",lqr\n"), std::string::npos);
}

// Problem 4 with defaults: max |V - V*| / max |V*| <= 1e-6 on 20000 held-out points (measured
// 2e-8), and every start converges; with --u_max=0.5 too, within the limit.
TEST_F(DriverTest, DetumblingAccuracyAndClosedLoop) {
  Result r = Run(XTFC_DETUMBLING, "--output_dir=" + (dir_ / "free").string());
  ASSERT_EQ(r.code, 0) << r.err;
  nlohmann::json j = Summary(dir_ / "free");
  EXPECT_EQ(j["validation"]["points"], 20000);
  EXPECT_LE(j["validation"]["max_abs_value_error"].get<double>() /
                j["validation"]["max_abs_exact_value"].get<double>(),
            1e-6);
  EXPECT_EQ(j["closed_loop"]["converged_fraction"].get<double>(), 1.0);

  // Under the torque box the domain's fit loses closed-loop runs from two corners: the first
  // region round removes those losses, so it is kept although the median gap grows (the
  // training-region rule). The fit stays loose (HJB rms ~8% of r at the kinks of the clip), and
  // from a few starts its closed loop, converging from every one, costs a little more than the
  // limited LQR's: the driver says both and exits 5. (The neurons at the driver's earlier size,
  // where the rule was measured, without the LQR's runs; its defaults, the spline, take 5x
  // longer.)
  r = Run(XTFC_DETUMBLING,
          "--u_max=0.5 --basis=neurons --region_lqr_runs=false --num_hidden=300 "
          "--num_points=2000 --weight_scale=0.5 --residual_weighting=uniform --output_dir=" +
              (dir_ / "limited").string());
  ASSERT_EQ(r.code, 5) << r.err;
  EXPECT_NE(r.err.find("verdict: loose fit"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("verdict: the learned closed loop does worse than the limited LQR"),
            std::string::npos)
      << r.err;
  j = Summary(dir_ / "limited");
  EXPECT_EQ(j["verdict"]["exit_code"], 5);
  EXPECT_GT(j["closed_loop"]["worse_than_lqr"].get<int>(), 0);
  EXPECT_GT(j["closed_loop"]["max_excess_over_lqr"].get<double>(), 0);
  EXPECT_EQ(j["training_region"]["rounds"], 2) << j["training_region"]["note"];
  EXPECT_EQ(j["training_region"]["closed_loop_diverged"], 0);
  EXPECT_EQ(j["training_region"]["closed_loop_unsettled"], 0);
  EXPECT_LT(j["training_region"]["lower"][0].get<double>(), -1.0);
  EXPECT_TRUE(j["validation"]["max_abs_value_error"].is_null());  // no closed form with limits
  EXPECT_EQ(j["closed_loop"]["converged_fraction"].get<double>(), 1.0);
  EXPECT_LE(j["closed_loop"]["max_control_violation"].get<double>(), 0.0);
}

// The six-state attitude problem: its own parameters (Q has six entries), nobody else's; a small
// run verified at a few starts, where no realised cost may beat the trajectory optimum, and its
// saved model read back by xtfc_eval through the registry.
TEST_F(DriverTest, AttitudeSixStates) {
  const struct {
    const char* args;
    const char* expect;
  } cases[] = {
      {"--q_diag=1,1,1", "--q_diag: expected 6 values"},
      {"--mass=2", "--mass: unknown flag"},
      {"--inertia=1,0,0,0,-2,0,0,0,3", "--inertia: must be positive definite"},
      {"--inertia=1,1,0,0,2,0,0,0,3", "--inertia: must be symmetric"},
      {"--inertia=1,0,0,0,1,0,0,0", "--inertia: expected 9 values, got 8"},
      {"--r_diag=1,1,1 --control_weight=1,0,0,0,1,0,0,0,1", "--r_diag: give either"},
  };
  for (const auto& c : cases) {
    const Result r = Run(XTFC_ATTITUDE, c.args);
    EXPECT_EQ(r.code, 1) << c.args << ": " << r.err;
    EXPECT_EQ(r.err.rfind("error: " + std::string(c.expect), 0), 0u) << c.args << ": " << r.err;
  }
  const fs::path model = dir_ / "attitude.json";
  const Result r = Run(XTFC_ATTITUDE,
                       "--num_hidden=60 --num_points=600 --rollout_starts=0 "
                       "--training_region=domain --mc_trajectories=2 --verify_starts=3 "
                       "--save_model=" + model.string() + " --output_dir=" + (dir_ / "run").string());
  ASSERT_NE(r.code, 1) << r.err;
  ASSERT_NE(r.code, 2) << r.err;
  const nlohmann::json j = Summary(dir_ / "run");
  EXPECT_EQ(j["problem"], "attitude");
  EXPECT_EQ(j["num_states"], 6);
  EXPECT_EQ(j["settings"]["horizon"], 200.0);
  EXPECT_EQ(j["verification"]["verified"], 3);
  EXPECT_EQ(j["verification"]["learned_not_converged"], 0);
  // J_opt is a minimum over all controls: the learned loop's cost cannot be below it.
  EXPECT_GE(j["verification"]["median_learned_gap"].get<double>(), -1e-6);
  EXPECT_GE(j["verification"]["median_lqr_gap"].get<double>(), -1e-6);
  std::ofstream(dir_ / "states.csv") << "0.1,-0.2,0.05,0.02,0,-0.05\n";
  const Result e = Run(XTFC_EVAL, "--model=" + model.string() + " --points=" +
                                      (dir_ / "states.csv").string());
  EXPECT_EQ(e.code, 0) << e.err;
  EXPECT_NE(e.out.find("0.1,-0.2,0.05,0.02,0,-0.05,"), std::string::npos) << e.out;
}

// The six-state exact family: with k = 0 V* is quadratic, which the Hessian constraint holds
// exactly, also with a state-dependent B; its own parameters are checked.
TEST_F(DriverTest, ExactSixStatesQuadratic) {
  for (const char* args : {"--quartic=-1", "--input_variation=nan", "--inertia=1,0,0,0,1,0,0,0,1"}) {
    const Result r = Run(XTFC_EXACT6, args);
    EXPECT_EQ(r.code, 1) << args << ": " << r.err;
  }
  const Result r = Run(XTFC_EXACT6, "--quartic=0 --input_variation=0.5 --mc_trajectories=2 "
                                    "--output_dir=" + (dir_ / "run").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = Summary(dir_ / "run");
  EXPECT_EQ(j["num_states"], 6);
  EXPECT_LE(j["validation"]["max_abs_value_error"].get<double>() /
                j["validation"]["max_abs_exact_value"].get<double>(),
            1e-10);
  EXPECT_LE(j["validation"]["max_abs_control_error"].get<double>(), 1e-9);
}

// --horizon=0 runs the closed loop over 20 time constants of the LQR closed loop: the double
// integrator's poles have real part -sqrt(3)/2, so 40/sqrt(3) s. Too short a horizon, where
// neither loop comes home, says so and names that horizon; the chain's driver defaults to it.
TEST_F(DriverTest, AutomaticHorizonFollowsTheLqr) {
  const double expected = 40 / std::sqrt(3.0);
  Result r = Run(XTFC_DOUBLE_INTEGRATOR, "--horizon=0 --mc_trajectories=4 --output_dir=" +
                                             (dir_ / "auto").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(Slurp(dir_ / "auto" / "summary.json"));
  EXPECT_EQ(j["settings"]["horizon"].get<double>(), 0.0);  // the flag; the horizon run:
  EXPECT_NEAR(j["closed_loop"]["horizon"].get<double>(), expected, 1e-9 * expected);
  EXPECT_EQ(j["closed_loop"]["converged_fraction"].get<double>(), 1.0) << j["closed_loop"];
  r = Run(XTFC_DOUBLE_INTEGRATOR, "--horizon=0.5 --mc_trajectories=4");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("neither closed loop came home within the horizon: 20 LQR time "
                       "constants are 23.1 s (--horizon=0)"),
            std::string::npos)
      << r.out;
  r = Run(XTFC_CHAIN, "--oscillators=2 --mc_trajectories=2");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out.find("neither closed loop"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("over 10 s"), std::string::npos) << r.out;
}

// The chain's length is a flag: each length runs its own instantiation, a saved model brings its
// own back, and a length not built is refused before any work.
TEST_F(DriverTest, ChainLengthIsAFlag) {
  for (const char* args : {"--oscillators=7", "--oscillators=1", "--oscillators=3x",
                           "--oscillators=", "--hardening=-1", "--dissipation=0",
                           "--stiffness=inf", "--quartic=1"}) {
    const Result r =
        Run(XTFC_CHAIN, std::string(args) + " --output_dir=" + (dir_ / "bad").string());
    EXPECT_EQ(r.code, 1) << args << ": " << r.err;
    EXPECT_NE(r.err.find("error: "), std::string::npos) << args << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "bad")) << args;
  }
  // Quadratic V* (hardening 0) is the LQR value, which the Hessian constraint holds exactly.
  const fs::path model = dir_ / "chain.json";
  Result r = Run(XTFC_CHAIN, "--oscillators=2 --hardening=0 --mc_trajectories=0 --save_model=" +
                                 model.string() + " --output_dir=" + (dir_ / "run").string());
  ASSERT_EQ(r.code, 0) << r.err;
  nlohmann::json j = Summary(dir_ / "run");
  EXPECT_EQ(j["problem"], "chain");
  EXPECT_EQ(j["num_states"], 4);
  EXPECT_LE(j["validation"]["max_abs_value_error"].get<double>() /
                j["validation"]["max_abs_exact_value"].get<double>(),
            1e-10);
  // The model's length picks the driver: four columns in, V* = |p|^2 / 2 + springs out.
  {
    std::ofstream points(dir_ / "points.csv");
    points << "q1,q2,p1,p2\n0.5,-0.25,0.125,1\n";
  }
  r = Run(XTFC_CHAIN, "--model=" + model.string() + " --points=" + (dir_ / "points.csv").string());
  ASSERT_EQ(r.code, 0) << r.err;
  std::istringstream out(r.out);
  std::string header, row;
  std::getline(out, header);
  std::getline(out, row);
  EXPECT_EQ(header.rfind("q1,q2,p1,p2,V,", 0), 0u) << header;
  std::vector<double> fields;
  std::stringstream cells(row);
  for (std::string cell; std::getline(cells, cell, ',');) fields.push_back(std::stod(cell));
  ASSERT_GE(fields.size(), 5u) << row;
  const double exact = 0.5 * (0.125 * 0.125 + 1.0) + 0.5 * (0.25 + 0.75 * 0.75);
  EXPECT_NEAR(fields[4], exact, 1e-10 * exact) << row;
  // A length beside a model is the model's to give.
  r = Run(XTFC_CHAIN, "--model=" + model.string() + " --oscillators=3 --points=" +
                          (dir_ / "points.csv").string());
  EXPECT_EQ(r.code, 1) << r.err;
}

// The paper's constrained Problem 2.
TEST_F(DriverTest, NonlinearWithControlLimit) {
  const Result r = Run(XTFC_NONLINEAR, "--u_max=0.5 --mc_trajectories=100 --output_dir=" +
                                           (dir_ / "run").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = Summary(dir_ / "run");
  EXPECT_EQ(j["closed_loop"]["converged_fraction"].get<double>(), 1.0);
  EXPECT_LE(j["closed_loop"]["max_control_violation"].get<double>(), 0.0);
  EXPECT_EQ(j["settings"]["control_limit"], "");
  EXPECT_EQ(j["settings"]["weight_scale"].get<double>(), 1.0);  // the driver's, not the n-state 0.5
}

// A saved model evaluated by xtfc_eval reproduces the driver's V (value_grid.csv, 17 digits) and
// the control to 1e-12.
TEST_F(DriverTest, SavedModelReproducesTheDriver) {
  const fs::path model = dir_ / "model.json";
  Result r = Run(XTFC_NONLINEAR, "--mc_trajectories=0 --save_model=" + model.string() +
                                     " --output_dir=" + (dir_ / "run").string());
  ASSERT_EQ(r.code, 0) << r.err;
  // The validation grid's states, with a header of our own names.
  std::ifstream grid(dir_ / "run" / "value_grid.csv");
  std::ofstream points(dir_ / "points.csv");
  std::string line;
  std::getline(grid, line);
  points << "a,b\n";
  std::vector<double> values;
  while (std::getline(grid, line)) {
    std::stringstream row(line);
    std::string x1, x2, v;
    std::getline(row, x1, ',');
    std::getline(row, x2, ',');
    std::getline(row, v, ',');
    points << x1 << "," << x2 << "\n";
    values.push_back(std::stod(v));
  }
  points.close();
  r = Run(XTFC_EVAL, "--model=" + model.string() + " --points=" + (dir_ / "points.csv").string() +
                         " --out=" + (dir_ / "eval.csv").string());
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream eval(dir_ / "eval.csv");
  std::getline(eval, line);
  EXPECT_EQ(line, "a,b,V,dV_dx1,dV_dx2,u1");
  size_t k = 0;
  double max_v = 0, max_u = 0;
  while (std::getline(eval, line)) {
    std::stringstream row(line);
    std::string f[6];
    for (auto& field : f) std::getline(row, field, ',');
    ASSERT_LT(k, values.size());
    max_v = std::max(max_v, std::abs(std::stod(f[2]) - values[k++]));
    // u* = -x1 x2 is what the driver's policy approximates to ~5e-12.
    max_u = std::max(max_u, std::abs(std::stod(f[5]) + std::stod(f[0]) * std::stod(f[1])));
  }
  EXPECT_EQ(k, values.size());
  EXPECT_LE(max_v, 1e-12);
  EXPECT_LE(max_u, 1e-9);
}

// A saved model's closed loop from the user's start, through its driver and xtfc_eval alike;
// the tools that do not simulate refuse the closed-loop flags instead of ignoring them.
TEST_F(DriverTest, SavedModelsClosedLoopFromAStart) {
  const fs::path model = dir_ / "model.json";
  ASSERT_EQ(Run(XTFC_NONLINEAR, "--mc_trajectories=0 --save_model=" + model.string()).code, 0);
  const std::string flags = "--model=" + model.string() + " --x0=0.5,-0.5 --mc_trajectories=2";
  Result r = Run(XTFC_NONLINEAR, flags + " --output_dir=" + (dir_ / "driver").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("closed loop from 3 starts"), std::string::npos) << r.out;
  const nlohmann::json j = nlohmann::json::parse(Slurp(dir_ / "driver" / "closed_loop.json"));
  EXPECT_EQ(j["trajectories"], 3);
  EXPECT_EQ(j["worse_than_lqr"], 0);
  EXPECT_LE(j["max_excess_over_lqr"].get<double>(), 1e-6);
  EXPECT_EQ(j["converged_fraction"], 1.0);
  // V* is the LQR value here, so the realised cost matches V to the integration's accuracy.
  EXPECT_LE(j["median_cost_gap"].get<double>(), 1e-4);
  const std::string trajectories = Slurp(dir_ / "driver" / "trajectories.csv");
  EXPECT_EQ(trajectories.rfind("id,t,x1,x2,u1,cost,policy\n0,0,0.5,-0.5,", 0), 0u)
      << trajectories.substr(0, 200);
  EXPECT_NE(trajectories.find(",lqr\n"), std::string::npos);
  r = Run(XTFC_EVAL, flags + " --output_dir=" + (dir_ / "eval").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Slurp(dir_ / "eval" / "trajectories.csv"), trajectories);

  const std::pair<std::string, std::string> bad[] = {
      {"nonlinear --model=" + model.string() + " --x0=1", "--x0"},
      {"nonlinear " + flags + " --verify_starts=4", "--x0: simulates the model's closed loop"},
      {"nonlinear " + flags + " --horizon=-1", "--horizon"},
      {"eval " + flags + " --out=" + (dir_ / "v.csv").string(), "--out: only with --points"},
      {"verify " + flags, "--x0: xtfc_verify does not simulate the closed loop"},
  };
  for (const auto& [args, message] : bad) {
    const std::string tool = args.substr(0, args.find(' '));
    const std::string binary = tool == "eval" ? XTFC_EVAL : tool == "verify" ? XTFC_VERIFY
                                                                              : XTFC_NONLINEAR;
    r = Run(binary, args.substr(args.find(' ') + 1) + " --output_dir=" + (dir_ / "bad").string());
    EXPECT_EQ(r.code, 1) << args;
    EXPECT_NE(r.err.find(message), std::string::npos) << args << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "bad")) << args;
  }
}

// The driver itself evaluates and verifies its saved models (cli::Main), as xtfc_eval and
// xtfc_verify do, and refuses another problem's.
TEST_F(DriverTest, DriverEvaluatesAndVerifiesItsSavedModel) {
  const fs::path model = dir_ / "model.json";
  ASSERT_EQ(Run(XTFC_NONLINEAR, "--mc_trajectories=0 --save_model=" + model.string()).code, 0);
  std::ofstream(dir_ / "points.csv") << "0.5,-0.25\n-1,1\n";
  const std::string points = " --points=" + (dir_ / "points.csv").string();
  Result r = Run(XTFC_NONLINEAR, "--model=" + model.string() + points + " --out=" +
                                     (dir_ / "driver.csv").string());
  ASSERT_EQ(r.code, 0) << r.err;
  r = Run(XTFC_EVAL, "--model=" + model.string() + points + " --out=" +
                         (dir_ / "eval.csv").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Slurp(dir_ / "driver.csv"), Slurp(dir_ / "eval.csv"));

  r = Run(XTFC_NONLINEAR, "--model=" + model.string() + " --verify_starts=4 --output_dir=" +
                              (dir_ / "verified").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(Slurp(dir_ / "verified" / "verification.json"));
  EXPECT_EQ(j["verified"], 4);
  EXPECT_LE(j["max_value_error"].get<double>(), 1e-6);
  EXPECT_FALSE(j.contains("basis_fit"));
  EXPECT_EQ(j["learned_guess"], true);
  EXPECT_EQ(j["two_optima"], 0);
  EXPECT_GE(j["worst_value_start"].get<int>(), 0);
  EXPECT_LT(j["worst_value_start"].get<int>(), 4);
  EXPECT_LE(j["max_excess_over_lqr"].get<double>(), 1e-6);  // the LQR is optimal here
  EXPECT_NE(r.out.find(" at ["), std::string::npos) << r.out;  // where V is worst
  r = Run(XTFC_VERIFY, "--model=" + model.string() + " --num_starts=4 --verify_learned_guess=false"
                       " --output_dir=" + (dir_ / "one_guess").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json one =
      nlohmann::json::parse(Slurp(dir_ / "one_guess" / "verification.json"));
  EXPECT_EQ(one["learned_guess"], false);
  EXPECT_LE(one["max_value_error"].get<double>(), 1e-6);
  // Continuation from neighbours, on V* = x^T P x: nothing lower to find, and the flag's range is
  // checked before any work.
  r = Run(XTFC_VERIFY, "--model=" + model.string() + " --num_starts=4 --verify_neighbours=2"
                       " --output_dir=" + (dir_ / "continued").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json continued =
      nlohmann::json::parse(Slurp(dir_ / "continued" / "verification.json"));
  EXPECT_EQ(continued["neighbours"], 2);
  EXPECT_EQ(continued["continued"], 0);
  EXPECT_LE(continued["max_value_error"].get<double>(), 1e-6);
  r = Run(XTFC_VERIFY, "--model=" + model.string() + " --verify_neighbours=101 --output_dir=" +
                           (dir_ / "bad_neighbours").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--verify_neighbours: neighbours must be in [0, 100]"), std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "bad_neighbours"));

  // --basis_fit refits the saved model's features to the verified J_opt, through the driver and
  // xtfc_verify alike, and refuses what cannot hold out a start.
  r = Run(XTFC_VERIFY, "--model=" + model.string() + " --num_starts=8 --basis_fit --output_dir=" +
                           (dir_ / "basis").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("basis fit"), std::string::npos) << r.out;
  const nlohmann::json fit =
      nlohmann::json::parse(Slurp(dir_ / "basis" / "verification.json"))["basis_fit"];
  EXPECT_EQ(fit["fitted"].get<int>() + fit["held_out"].get<int>(), 8) << fit.dump();
  EXPECT_EQ(fit["held_out"], 2);
  EXPECT_LE(fit["model_max"].get<double>(), 1e-6);
  EXPECT_TRUE(std::isfinite(fit["held_out_max"].get<double>()));
  EXPECT_FALSE(fit.contains("sizes"));
  // --basis_sizes adds fresh bases on the same split, and is checked before any work.
  r = Run(XTFC_VERIFY, "--model=" + model.string() +
                           " --num_starts=8 --basis_fit --basis_sizes=3,5 --output_dir=" +
                           (dir_ / "sizes").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("  5 fresh"), std::string::npos) << r.out;
  const nlohmann::json sized =
      nlohmann::json::parse(Slurp(dir_ / "sizes" / "verification.json"))["basis_fit"];
  ASSERT_EQ(sized["sizes"].size(), 2u) << sized.dump();
  EXPECT_EQ(sized["sizes"][1]["num_hidden"], 5);
  EXPECT_TRUE(std::isfinite(sized["sizes"][0]["held_out_max"].get<double>())) << sized.dump();
  EXPECT_EQ(sized["held_out_max"], fit["held_out_max"]);
  for (const std::string& bad : {"0", "2.5", "3,", "x", "10001"}) {
    r = Run(XTFC_VERIFY, "--model=" + model.string() + " --num_starts=8 --basis_fit "
                         "--basis_sizes=" + bad + " --output_dir=" + (dir_ / "bad").string());
    EXPECT_EQ(r.code, 1) << bad;
    EXPECT_NE(r.err.find("--basis_sizes: "), std::string::npos) << bad << ": " << r.err;
  }
  r = Run(XTFC_VERIFY, "--model=" + model.string() + " --num_starts=8 --basis_sizes=3");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--basis_sizes: needs --basis_fit"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "bad"));
  r = Run(XTFC_NONLINEAR, "--model=" + model.string() + " --verify_starts=8 --basis_fit");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("refit, held out"), std::string::npos) << r.out;
  r = Run(XTFC_NONLINEAR, "--model=" + model.string() + " --verify_starts=4 --basis_fit");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--basis_fit: refits the features to the verification's J_opt and needs "
                       "at least 8 starts"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("got 4"), std::string::npos) << r.err;
  r = Run(XTFC_NONLINEAR, "--basis_fit --output_dir=" + (dir_ / "no").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("got 0"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "no"));
  // A training run's verification gets it too, in summary.json.
  r = Run(XTFC_NONLINEAR, "--mc_trajectories=0 --verify_starts=8 --basis_fit --output_dir=" +
                              (dir_ / "trained").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json trained =
      nlohmann::json::parse(Slurp(dir_ / "trained" / "summary.json"))["verification"]["basis_fit"];
  EXPECT_EQ(trained["held_out"], 2) << trained.dump();
  EXPECT_LE(trained["model_max"].get<double>(), 1e-6);

  r = Run(XTFC_PENDULUM, "--model=" + model.string() + points);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--model: a model of the nonlinear problem, not of pendulum"),
            std::string::npos) << r.err;
  r = Run(XTFC_NONLINEAR, "--model=" + model.string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--model: give --points, --verify_starts, --x0 (the closed loop) or "
                       "--export_c"),
            std::string::npos)
      << r.err;
  r = Run(XTFC_NONLINEAR, points);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--points/--out: evaluate a saved model"), std::string::npos) << r.err;
  // Nothing given beside a saved model is silently dropped.
  const struct {
    std::string args, expect;
  } refused[] = {
      {points + " --u_max=1", "--u_max: not with --model"},
      {points + " --save_model=" + (dir_ / "again.json").string(), "--save_model: not with"},
      {" --verify_starts=2 --out=" + (dir_ / "never.csv").string(), "--out: only with --points"},
      {points + " --num_hidden=50", "--num_hidden: a training setting, not used with --model"},
      {" --verify_starts=2 --residual_weighting=relative", "--residual_weighting: a training"},
  };
  for (const auto& c : refused) {
    r = Run(XTFC_NONLINEAR, "--model=" + model.string() + c.args);
    EXPECT_EQ(r.code, 1) << c.args;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.args << ": " << r.err;
  }
  // The same for the tools on saved models; what acts on a saved model is still accepted.
  r = Run(XTFC_EVAL, "--model=" + model.string() + points + " --regularization=1e-9");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--regularization: a training setting"), std::string::npos) << r.err;
  r = Run(XTFC_VERIFY, "--model=" + model.string() + " --num_starts=2 --max_num_iterations=3");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--max_num_iterations: a training setting"), std::string::npos) << r.err;
  r = Run(XTFC_NONLINEAR, "--model=" + model.string() + " --verify_starts=2 --seed=4 "
                          "--cost_gap_tolerance=0.5 --fit_tolerance=0.5 --verify_threads=1");
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "again.json"));
  EXPECT_FALSE(fs::exists(dir_ / "never.csv"));
}

TEST_F(DriverTest, EvalRejectsBadInput) {
  const fs::path model = dir_ / "model.json";
  ASSERT_EQ(Run(XTFC_DOUBLE_INTEGRATOR, "--mc_trajectories=0 --max_num_iterations=2 --save_model=" +
                                            model.string()).code, 0);
  std::ofstream(dir_ / "three.csv") << "1,2,3\n";
  std::ofstream(dir_ / "text.csv") << "x1,x2\n0.1,0.2\nfoo,0.3\n";
  std::ofstream(dir_ / "empty.csv") << "x1,x2\n";
  std::ofstream(dir_ / "half.csv") << "0.1,abc\n0.2,0.3\n";
  const std::string text = Slurp(model);
  std::ofstream(dir_ / "truncated.json") << text.substr(0, text.size() / 3);
  // Finite numbers whose V overflows.
  nlohmann::json extreme = nlohmann::json::parse(text);
  for (auto& b : extreme["beta"]) b = 1e308;
  std::ofstream(dir_ / "extreme.json") << extreme.dump();
  std::ofstream(dir_ / "ok.csv") << "5,5\n";
  // A model file is input: it may set its problem's parameters and nothing else.
  nlohmann::json hostile = nlohmann::json::parse(text);
  hostile["problem_parameters"]["out"] = (dir_ / "overwritten").string();
  std::ofstream(dir_ / "hostile_out.json") << hostile.dump();
  hostile = nlohmann::json::parse(text);
  hostile["problem_parameters"]["flagfile"] = "/etc/passwd";
  std::ofstream(dir_ / "hostile_flagfile.json") << hostile.dump();
  hostile = nlohmann::json::parse(text);
  hostile["problem_parameters"]["mass"] = "2";
  std::ofstream(dir_ / "foreign.json") << hostile.dump();
  // The quadratic part is the problem's LQR P under the Hessian constraint, zero otherwise: a
  // negative definite or perturbed one, or the file renamed to another two-state problem (whose
  // shapes and parameters fit), is refused.
  nlohmann::json edited = nlohmann::json::parse(text);
  for (auto& row : edited["quadratic"]) {
    for (auto& q : row) q = -q.get<double>();
  }
  std::ofstream(dir_ / "negative.json") << edited.dump();
  edited = nlohmann::json::parse(text);
  edited["quadratic"][1][1] = edited["quadratic"][1][1].get<double>() * (1 + 1e-6);
  std::ofstream(dir_ / "perturbed.json") << edited.dump();
  edited = nlohmann::json::parse(text);
  edited["problem"] = "nonlinear";
  std::ofstream(dir_ / "renamed.json") << edited.dump();
  edited = nlohmann::json::parse(text);
  edited["origin_constraint"] = "value_and_gradient";
  std::ofstream(dir_ / "unconstrained.json") << edited.dump();
  const struct {
    std::string args, expect;
  } cases[] = {
      {"--points=" + (dir_ / "three.csv").string(), "--model: required"},
      {"--model=" + model.string(), "--points: required"},
      {"--model=" + model.string() + " --points=" + (dir_ / "three.csv").string(), "3 columns"},
      {"--model=" + model.string() + " --points=" + (dir_ / "text.csv").string(), "line 3"},
      {"--model=" + model.string() + " --points=" + (dir_ / "empty.csv").string(), "no states"},
      {"--model=" + model.string() + " --points=" + (dir_ / "half.csv").string(), "line 1 is not"},
      {"--model=" + (dir_ / "extreme.json").string() + " --points=" + (dir_ / "ok.csv").string(),
       "V or u is not finite"},
      {"--model=" + (dir_ / "truncated.json").string() + " --points=" + (dir_ / "text.csv").string(),
       "not valid JSON"},
      {"--model=" + (dir_ / "nope.json").string() + " --points=" + (dir_ / "text.csv").string(),
       "cannot open"},
      {"--model=" + dir_.string() + " --points=" + (dir_ / "text.csv").string(), "is a directory"},
      {"--model=" + model.string() + " --points=" + dir_.string(), "is a directory"},
      {"--model=" + (dir_ / "hostile_out.json").string() + " --points=" + (dir_ / "ok.csv").string(),
       "'out' is not a parameter of the double_integrator problem"},
      {"--model=" + (dir_ / "hostile_flagfile.json").string() +
           " --points=" + (dir_ / "ok.csv").string(),
       "'flagfile' is not a parameter"},
      {"--model=" + (dir_ / "foreign.json").string() + " --points=" + (dir_ / "ok.csv").string(),
       "'mass' is not a parameter"},
      {"--model=" + (dir_ / "negative.json").string() + " --points=" + (dir_ / "ok.csv").string(),
       "--model: " + (dir_ / "negative.json").string() +
           " (a double_integrator model): quadratic: not the LQR solution P of this problem"},
      {"--model=" + (dir_ / "perturbed.json").string() + " --points=" + (dir_ / "ok.csv").string(),
       "quadratic: not the LQR solution P of this problem, which origin_constraint "
       "value_gradient_hessian fixes: it differs by up to"},
      {"--model=" + (dir_ / "renamed.json").string() + " --points=" + (dir_ / "ok.csv").string(),
       "(a nonlinear model): quadratic: not the LQR solution P"},
      {"--model=" + (dir_ / "unconstrained.json").string() +
           " --points=" + (dir_ / "ok.csv").string(),
       "quadratic: must be zero with origin_constraint value_and_gradient"},
  };
  for (const auto& c : cases) {
    const Result r = Run(XTFC_EVAL, c.args + " --out=" + (dir_ / "never.csv").string());
    EXPECT_EQ(r.code, 1) << c.args;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.args << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "never.csv"));
  }
  EXPECT_FALSE(fs::exists(dir_ / "overwritten"));
  // Every tool that loads a model makes the same check, before writing anything.
  const std::string negative = "--model=" + (dir_ / "negative.json").string();
  for (const auto& [binary, args] : std::vector<std::pair<std::string, std::string>>{
           {XTFC_EVAL, negative + " --x0=0.5,0.5 --mc_trajectories=0"},
           {XTFC_VERIFY, negative + " --num_starts=2"},
           {XTFC_EXPORT, negative},
           {XTFC_DOUBLE_INTEGRATOR, negative + " --verify_starts=2"},
           {XTFC_DOUBLE_INTEGRATOR, negative + " --export_c"}}) {
    const Result r = Run(binary, args + " --output_dir=" + (dir_ / "never").string());
    EXPECT_EQ(r.code, 1) << binary << " " << args;
    EXPECT_EQ(r.err.rfind("error: --model: " + (dir_ / "negative.json").string() +
                              " (a double_integrator model): quadratic: not the LQR solution",
                          0),
              0u)
        << binary << " " << args << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "never")) << binary << " " << args;
  }

  // --out is replaced whole by a rename: a link, a pipe or an input in its place is refused and
  // left as it was.
  nlohmann::json inverted = nlohmann::json::parse(text);
  inverted["domain"]["lower"][0] = 2.0;
  std::ofstream(dir_ / "inverted.json") << inverted.dump();
  std::ofstream(dir_ / "target.csv") << "kept\n";
  fs::create_symlink(dir_ / "target.csv", dir_ / "link.csv");
  ASSERT_EQ(mkfifo((dir_ / "fifo").c_str(), 0600), 0);
  const std::string ok = " --points=" + (dir_ / "ok.csv").string();
  const struct {
    std::string args, expect;
  } outputs[] = {
      {"--model=" + model.string() + ok + " --out=" + (dir_ / "link.csv").string(),
       "--out: " + (dir_ / "link.csv").string() + " is a symbolic link"},
      {"--model=" + model.string() + ok + " --out=" + (dir_ / "fifo").string(),
       "is not a regular file"},
      {"--model=" + model.string() + ok + " --out=" + (dir_ / "ok.csv").string(),
       "is the --points file, which it would replace"},
      {"--model=" + model.string() + ok + " --out=" + model.string(),
       "is the --model file, which it would replace"},
      {"--model=" + model.string() + ok + " --output_dir=" + (dir_ / "never").string(),
       "--output_dir: not with --points"},
      {"--model=" + model.string() + ok + " --export_c", "--export_c: xtfc_eval does not export"},
      {"--model=" + (dir_ / "inverted.json").string() + ok,
       "'domain': lower[0] is not below upper[0]"},
      {"--model=" + model.string() + " --x0=0,0", "--x0: the origin is the equilibrium"},
      // Starts where r or V overflow, or absurdly far out, are refused before any solver runs
      // (not left to Ceres, which logs its own lines when the dynamics overflow).
      {"--model=" + model.string() + " --x0=1e308,1e308",
       "--x0: the running cost r(x) is not finite there"},
      {"--model=" + model.string() + " --x0=1e20,0",
       "--x0: it lies 1e+20 half widths outside the model's training box (at most 10)"},
      {"--model=" + (dir_ / "extreme.json").string() + " --x0=0.5,0.5",
       "--x0: the model's V, grad V or u is not finite there"},
  };
  for (const auto& c : outputs) {
    const Result r = Run(XTFC_EVAL, c.args);
    EXPECT_EQ(r.code, 1) << c.args;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << c.args << ": " << r.err;
  }
  EXPECT_EQ(Slurp(dir_ / "target.csv"), "kept\n");
  EXPECT_TRUE(fs::is_symlink(dir_ / "link.csv"));
  EXPECT_TRUE(fs::is_fifo(dir_ / "fifo"));
  EXPECT_EQ(Slurp(dir_ / "ok.csv"), "5,5\n");
  EXPECT_EQ(Slurp(model), text);
  EXPECT_FALSE(fs::exists(dir_ / "never"));
  // The origin is refused as a verification start too, and a driver's names for xtfc_verify's
  // own flags are not ignored.
  std::ofstream(dir_ / "origin.csv") << "x1,x2\n0.5,0.5\n0,0\n";
  std::ofstream(dir_ / "huge.csv") << "x1,x2\n0.5,0.5\n1e308,1e308\n";
  std::ofstream(dir_ / "far.csv") << "x1,x2\n-5000,0.5\n";
  const struct {
    std::string args, expect;
  } verifications[] = {
      {"--starts=" + (dir_ / "origin.csv").string(), "--starts: row 2 is the origin"},
      {"--starts=" + (dir_ / "huge.csv").string(),
       "--starts: row 2: the running cost r(x) is not finite there"},
      {"--starts=" + (dir_ / "far.csv").string(),
       "--starts: row 1: it lies 5e+03 half widths outside the model's training box"},
      {"--starts=" + (dir_ / "ok.csv").string() + " --num_starts=3",
       "--num_starts: not with --starts"},
      {"--verify_starts=5", "--verify_starts: a driver's flag; xtfc_verify's is --num_starts"},
      {"--verify_threads=1", "--verify_threads: a driver's flag; xtfc_verify's is --threads"},
      {"--prefix=p", "--prefix: xtfc_verify does not export"},
  };
  for (const auto& c : verifications) {
    const Result r = Run(XTFC_VERIFY, "--model=" + model.string() + " " + c.args +
                                          " --output_dir=" + (dir_ / "never").string());
    EXPECT_EQ(r.code, 1) << c.args;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << c.args << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "never")) << c.args;
  }
  // A driver on its saved model: --points evaluates, so verification flags beside it are refused.
  Result r = Run(XTFC_DOUBLE_INTEGRATOR, "--model=" + model.string() + ok + " --verify_starts=2");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--verify_starts: not with --points"), std::string::npos) << r.err;
  // Spaces around a list's numbers are spaces, on either side of the comma.
  r = Run(XTFC_EVAL, "--model=" + model.string() + " '--x0= 0.5 , -0.5 ' --mc_trajectories=0");
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("closed loop from 1 starts"), std::string::npos) << r.out;
  // --mc_trajectories=0 asks for no closed loop, beside a verification as in training.
  r = Run(XTFC_DOUBLE_INTEGRATOR,
          "--model=" + model.string() + " --verify_starts=2 --mc_trajectories=0");
  EXPECT_EQ(r.code, 0) << r.err;

  // The saved model lists its own problem's parameters only.
  const nlohmann::json saved = nlohmann::json::parse(text);
  EXPECT_TRUE(saved["problem_parameters"].contains("state_weight"));
  EXPECT_FALSE(saved["problem_parameters"].contains("mass"));
  // A model saved when every problem's parameters were recorded (at their defaults) still loads.
  nlohmann::json older = saved;
  older["problem_parameters"]["mass"] = "1";
  older["problem_parameters"]["q_diag"] = "";
  std::ofstream(dir_ / "older.json") << older.dump();
  EXPECT_EQ(Run(XTFC_EVAL, "--model=" + (dir_ / "older.json").string() + " --points=" +
                               (dir_ / "ok.csv").string()).code, 0);
}

// Streaming across chunks: every row of a file larger than one chunk, equal to the library's
// values; a bad line in a later chunk still leaves no --out file behind, nor a temporary.
TEST_F(DriverTest, EvalStreamsLargeFiles) {
  const fs::path model = dir_ / "model.json";
  ASSERT_EQ(Run(XTFC_NONLINEAR, "--mc_trajectories=0 --save_model=" + model.string()).code, 0);
  xtfc::SavedModel saved;
  std::string error;
  ASSERT_TRUE(xtfc::LoadModel(model.string(), &saved, &error)) << error;
  const xtfc::Nonlinear problem;
  const xtfc::Policy<xtfc::Nonlinear> policy(problem, saved.model);
  const int rows = 10000;
  {
    std::ofstream good(dir_ / "good.csv"), bad(dir_ / "bad.csv");
    good << std::setprecision(17);
    bad << std::setprecision(17);
    for (int r = 0; r < rows; ++r) {
      const double x1 = std::sin(0.37 * r), x2 = std::cos(0.11 * r);
      good << x1 << "," << x2 << "\n";
      bad << (r == 6000 ? std::string("0.1,abc") : std::to_string(x1) + "," + std::to_string(x2))
          << "\n";
    }
  }
  Result r = Run(XTFC_EVAL, "--model=" + model.string() + " --points=" +
                                (dir_ / "good.csv").string() + " --out=" + (dir_ / "v.csv").string());
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream in(dir_ / "v.csv");
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "x1,x2,V,dV_dx1,dV_dx2,u1");
  int count = 0;
  while (std::getline(in, line)) {
    double x[2], v, g[2], u;
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf,%lf", &x[0], &x[1], &v, &g[0], &g[1], &u), 6);
    double u_lib[1], g_lib[2];
    EXPECT_NEAR(v, policy.Evaluate(x, u_lib, g_lib), 1e-12) << line;
    EXPECT_NEAR(u, u_lib[0], 1e-12);
    ++count;
  }
  EXPECT_EQ(count, rows);
  r = Run(XTFC_EVAL, "--model=" + model.string() + " --points=" + (dir_ / "bad.csv").string() +
                         " --out=" + (dir_ / "never.csv").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--points: line 6001 is not 2 finite numbers"), std::string::npos) << r.err;
  for (const auto& entry : fs::directory_iterator(dir_)) {
    EXPECT_EQ(entry.path().filename().string().find("never.csv"), std::string::npos);
  }
}

TEST_F(DriverTest, UnknownFlagIsAnError) {
  const Result r = Run(XTFC_NONLINEAR, "--no_such_flag=1");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.err.find("no_such_flag"), std::string::npos);
}

// --verify_starts: V and the closed loop against trajectory optimisation, in summary.json and
// verification.csv. Problem 2's V* is exact here (the LQR value), so both agree to the
// optimiser's accuracy (1e-6, the issue's bound for closed forms).
TEST_F(DriverTest, VerifyStartsReport) {
  const fs::path out = dir_ / "run";
  const Result r = Run(XTFC_NONLINEAR, "--verify_starts=6 --output_dir=" + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("verification against trajectory optimisation, 6 starts"),
            std::string::npos) << r.out;
  const nlohmann::json j = nlohmann::json::parse(Slurp(out / "summary.json"));
  const auto& v = j["verification"];
  EXPECT_EQ(v["starts"], 6);
  EXPECT_EQ(v["verified"], 6);
  EXPECT_LE(v["max_value_error"].get<double>(), 1e-6);
  EXPECT_LE(v["max_learned_gap"].get<double>(), 1e-6);
  EXPECT_EQ(v["learned_worse_than_lqr"], 0);
  for (const char* key : {"type", "lower", "upper", "rounds", "closed_loop_states_outside"}) {
    EXPECT_TRUE(j["training_region"].contains(key)) << key;
  }
  EXPECT_GT(j["sublevel_set"]["domain_fraction"].get<double>(), 0.0);
  EXPECT_EQ(j["verdict"]["exit_code"], 0);
  EXPECT_TRUE(j["verdict"]["messages"].empty());
  const std::string csv = Slurp(out / "verification.csv");
  EXPECT_EQ(csv.rfind("id,x1,x2,j_opt,j_opt_error,optimizer_converged,", 0), 0u);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 7);
  // The first starts are the domain's corners.
  EXPECT_NE(csv.find("\n0,-1,-1,"), std::string::npos) << csv;
}

// Verdicts: a loose fit or an unconverged refinement exits 4, a closed loop that contradicts V
// exits 5; each says why on stderr and the outputs are still written.
TEST_F(DriverTest, HonestVerdicts) {
  Result r = Run(XTFC_NONLINEAR, "--u_max=0.5 --fit_tolerance=1e-9 --output_dir=" +
                                     (dir_ / "loose").string());
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_NE(r.err.find("verdict: loose fit: the rms HJB residual is"), std::string::npos) << r.err;
  EXPECT_EQ(Summary(dir_ / "loose")["verdict"]["exit_code"], 4);

  r = Run(XTFC_NONLINEAR, "--u_max=0.5 --policy_iterations=0 --max_num_iterations=2 "
                          "--stall_tolerance=0 --residual_tolerance=0");
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_NE(r.err.find("verdict: the refinement did not converge in 2 iterations"),
            std::string::npos) << r.err;

  r = Run(XTFC_NONLINEAR, "--u_max=0.5 --cost_gap_tolerance=1e-9 --mc_trajectories=5");
  EXPECT_EQ(r.code, 5) << r.err;
  EXPECT_NE(r.err.find("verdict: the closed loop contradicts V: median |J - V| / V ="),
            std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("error:"), std::string::npos) << r.err;
}

// At the driver's seeds the clipped pendulum's grown region improves the boundary's closed loop
// but wrecks the fit on the domain: rejected, and the summary says why.
TEST_F(DriverTest, PendulumClippedRegionRejected) {
  // The fit the rule was measured on: unbounded weights, no rollout fit, the earlier size and
  // scale.
  const Result r = Run(XTFC_PENDULUM, "--control_limit=clip --basis=neurons --regularization=0 "
                                      "--rollout_starts=0 "
                                      "--num_hidden=200 --num_points=2000 --weight_scale=1 "
                                      "--mc_trajectories=0 --output_dir=" + dir_.string());
  EXPECT_EQ(r.code, 5) << r.err;  // its closed loop from --x0 is poor, region or not
  const nlohmann::json region = Summary(dir_)["training_region"];
  EXPECT_EQ(region["rounds"], 1);
  EXPECT_NE(region["note"].get<std::string>().find("the HJB residual on the domain grew"),
            std::string::npos) << region;
  EXPECT_EQ(region["upper"][1], 2.0);
}

// With --basis=spline the Ceres flags left unset take the spline's defaults, over a driver's own
// (detumbling's cgnr is the neurons'); a flag given is kept, and an iterative solver keeps LM.
TEST_F(DriverTest, SplineTakesItsCeresDefaults) {
  const std::string small = " --basis=spline --spline_spacing=0.5 --max_num_iterations=2 "
                            "--training_region=domain --mc_trajectories=0 --rollout_starts=0";
  const struct {
    std::string args;
    const char* linear_solver;
    const char* strategy;
  } cases[] = {{"", "sparse_normal_cholesky", "dogleg"},
               {"--linear_solver=cgnr", "cgnr", "levenberg_marquardt"},
               {"--trust_region_strategy=levenberg_marquardt", "sparse_normal_cholesky",
                "levenberg_marquardt"}};
  int i = 0;
  for (const auto& c : cases) {
    const fs::path out = dir_ / std::to_string(i++);
    const Result r = Run(XTFC_DETUMBLING, c.args + small + " --output_dir=" + out.string());
    ASSERT_TRUE(fs::exists(out / "summary.json")) << c.args << ": " << r.err;
    const nlohmann::json j = Summary(out)["solver"];
    EXPECT_EQ(j["basis"], "spline") << c.args;
    EXPECT_EQ(j["linear_solver"], c.linear_solver) << c.args;
    EXPECT_EQ(j["trust_region_strategy"], c.strategy) << c.args;
    EXPECT_EQ(j["spline_cells"], nlohmann::json::array({4, 4, 4})) << c.args;
    EXPECT_EQ(j["num_hidden"], 7 * 7 * 7) << c.args;
  }
}

// A driver's defaults live with its problem (Pendulum::DriverDefaults) and may follow its
// parameters: lambda, the rollout weight and the basis follow the limit, unless the command line
// gives them. The saved model records the problem typed, through its declaration.
TEST_F(DriverTest, DriverDefaultsFollowTheProblem) {
  const std::string small = " --num_hidden=20 --num_points=200 --rollout_starts=0 "
                            "--training_region=domain --mc_trajectories=0 --max_num_iterations=2 "
                            "--spline_spacing=0.2";
  const struct {
    std::string args;
    double lambda;
    double weight_scale;
    double rollout_weight;
    const char* limit;
    const char* basis;
  } cases[] = {{"--control_limit=clip", 1e-24, 2.0, 1000.0, "clip", "spline"},
               {"", 1e-28, 2.0, 100.0, "tanh", "spline"},
               {"--control_limit=none", 1e-28, 2.0, 100.0, "none", "neurons"},
               {"--control_limit=clip --regularization=0 --weight_scale=0.5 --rollout_weight=10 "
                "--basis=neurons",
                0.0, 0.5, 10.0, "clip", "neurons"}};
  int i = 0;
  for (const auto& c : cases) {
    const fs::path out = dir_ / std::to_string(i++);
    const Result r = Run(XTFC_PENDULUM, c.args + small + " --save_model=" +
                                            (out / "m.json").string() +
                                            " --output_dir=" + out.string());
    ASSERT_TRUE(fs::exists(out / "summary.json")) << c.args << ": " << r.err;
    const nlohmann::json j = Summary(out);
    EXPECT_EQ(j["settings"]["regularization"].get<double>(), c.lambda) << c.args;
    EXPECT_EQ(j["settings"]["weight_scale"].get<double>(), c.weight_scale) << c.args;
    EXPECT_EQ(j["settings"]["rollout_weight"].get<double>(), c.rollout_weight) << c.args;
    EXPECT_EQ(j["settings"]["num_hidden"], 20);
    // A limit makes the spline the basis, and the Ceres flags left unset take its defaults.
    const bool spline = std::string(c.basis) == "spline";
    EXPECT_EQ(j["solver"]["basis"], c.basis) << c.args;
    EXPECT_EQ(j["solver"]["trust_region_strategy"], spline ? "dogleg" : "levenberg_marquardt");
    const nlohmann::json saved = nlohmann::json::parse(Slurp(out / "m.json"));
    EXPECT_EQ(saved["problem_parameters"]["mass"], "1");
    EXPECT_EQ(saved["problem_parameters"]["q_diag"], "1,1");
    EXPECT_EQ(saved["problem_parameters"]["control_limit"], c.limit);
    if (std::string(c.limit) != "none") EXPECT_EQ(saved["problem_parameters"]["u_max"], "8");
  }
  // Only the problem's own parameters are this driver's flags.
  const Result pendulum = Run(XTFC_PENDULUM, "--helpfull");
  EXPECT_EQ(pendulum.code, 0);  // help asked for is not an error
  EXPECT_NE(pendulum.out.find("-mass (Mass m [kg].)"), std::string::npos);
  EXPECT_NE(pendulum.out.find("Usage: xtfc_pendulum"), std::string::npos);
  // Its defaults are the driver's, also where one follows another (lambda, the limit).
  EXPECT_NE(pendulum.out.find("default: \"tanh\""), std::string::npos);
  EXPECT_NE(pendulum.out.find("default: 9.9999999999999997e-29"), std::string::npos);  // 1e-28
  const Result integrator = Run(XTFC_DOUBLE_INTEGRATOR, "--help");
  EXPECT_EQ(integrator.code, 0);
  EXPECT_EQ(integrator.out.find("-mass "), std::string::npos);
  EXPECT_NE(integrator.out.find("-state_weight "), std::string::npos);
}

// Detumbling's basis follows its closed form: the neurons where V is the LQR value (Q R = k^2 I,
// no limit), else the spline at cells of 0.15 with the limited LQR's runs in the region.
TEST_F(DriverTest, DetumblingDefaultsFollowTheClosedForm) {
  const std::string small = " --num_points=200 --max_num_iterations=1 --training_region=domain "
                            "--mc_trajectories=0";
  const struct {
    std::string args;
    const char* basis;
    bool lqr_runs;
  } cases[] = {{"", "neurons", false},
               {"--q_diag=1,2,3", "spline", true},
               {"--u_max=0.5", "spline", true},
               {"--u_max=0.5 --basis=neurons --region_lqr_runs=false", "neurons", false}};
  int i = 0;
  for (const auto& c : cases) {
    const fs::path out = dir_ / std::to_string(i++);
    Run(XTFC_DETUMBLING, c.args + small + " --output_dir=" + out.string());
    ASSERT_TRUE(fs::exists(out / "summary.json")) << c.args;
    const nlohmann::json j = Summary(out);
    EXPECT_EQ(j["solver"]["basis"], c.basis) << c.args;
    EXPECT_EQ(j["settings"]["region_lqr_runs"].get<bool>(), c.lqr_runs) << c.args;
    EXPECT_EQ(j["settings"]["spline_spacing"].get<double>(), 0.15) << c.args;
  }
}

// xtfc_bench on a problem it does not know: a driver built on cli::Main (the chain is written as
// a user's problem is), measured from the files it writes; the setting's problem parameters are
// the driver's, checked by it.
TEST_F(DriverTest, BenchRunsAUsersDriver) {
  const fs::path csv = dir_ / "bench.csv";
  const std::string common = "--driver=" + std::string(XTFC_CHAIN) +
                             " --num_hidden=30 --num_points=300 --repetitions=1 --csv=" +
                             csv.string();
  Result r = Run(XTFC_BENCH, common + " --settings='oscillators=2 hardening=0'");
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string text = Slurp(csv);
  const size_t row = text.find("\nchain,30,300,\"oscillators=2 hardening=0\",trust_region,");
  ASSERT_NE(row, std::string::npos) << text;
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 2) << text;
  // The quadratic chain is exact to rounding; the row says so and what it measured.
  const std::string line = text.substr(row + 1, text.find('\n', row + 1) - row - 1);
  std::vector<std::string> cells;
  std::stringstream in(line);
  for (std::string cell; std::getline(in, cell, ',');) cells.push_back(cell);
  ASSERT_EQ(cells.size(), 25u) << line;
  EXPECT_LE(std::stod(cells[22]), 1e-10) << line;
  EXPECT_EQ(cells[23], "relative_value_error");
  EXPECT_GT(std::stod(cells[24]), 1.0) << line;  // peak RSS, MB
  fs::remove(csv);
  for (const std::string& bad : {std::string(" --settings=stiffness=-1"),
                                 std::string(" --problem=pendulum"),
                                 std::string(" --driver=") + dir_.string(),
                                 std::string(" --csv=") + (dir_ / "no" / "b.csv").string()}) {
    r = Run(XTFC_BENCH, common + bad);
    EXPECT_EQ(r.code, 1) << bad << ": " << r.err;
    EXPECT_EQ(r.err.rfind("error: ", 0), 0u) << bad << ": " << r.err;
    EXPECT_FALSE(fs::exists(csv)) << bad;
  }
}

// A seed at the top of uint64 is a seed like any other, recorded exactly.
TEST_F(DriverTest, LargestSeed) {
  const Result r = Run(XTFC_DOUBLE_INTEGRATOR, "--seed=18446744073709551615 --mc_trajectories=0 "
                                               "--output_dir=" + dir_.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Summary(dir_)["settings"]["seed"].get<uint64_t>(), 18446744073709551615ull);
}

// A fit whose weights cancel is said to carry rounding; bounded weights are not.
TEST_F(DriverTest, RoundingWarning) {
  Result r = Run(XTFC_NONLINEAR, "--u_max=0.5 --basis=neurons --rollout_starts=0 "
                                 "--mc_trajectories=0 --output_dir=" + (dir_ / "a").string());
  EXPECT_NE(r.err.find("warning: V carries rounding near"), std::string::npos) << r.err;
  EXPECT_GT(Summary(dir_ / "a")["validation"]["max_value_rounding"].get<double>(), 1e-6);
  r = Run(XTFC_NONLINEAR, "--u_max=0.5 --basis=neurons --rollout_starts=0 --mc_trajectories=0 "
                          "--regularization=1e-24");
  EXPECT_EQ(r.err.find("warning: V carries rounding"), std::string::npos) << r.err;
  r = Run(XTFC_NONLINEAR, "--mc_trajectories=0");
  EXPECT_EQ(r.err.find("warning: V carries rounding"), std::string::npos) << r.err;
}

// xtfc_export writes the pair, folds a constant B in, asks for a hook where B varies, and
// refuses bad input without writing anything.
TEST_F(DriverTest, ExportWritesTheCPair) {
  const std::string model = (dir_ / "m.json").string();
  ASSERT_EQ(Run(XTFC_DOUBLE_INTEGRATOR, "--mc_trajectories=0 --save_model=" + model).code, 0);
  Result r = Run(XTFC_EXPORT, "--model=" + model + " --prefix=di_ctl --output_dir=" +
                                  (dir_ / "c").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(Slurp(dir_ / "c" / "di_ctl.h").find("int di_ctl_policy(const double x[2], double u[1]"),
            std::string::npos);
  EXPECT_NE(Slurp(dir_ / "c" / "di_ctl.c").find("static const double gain[1][2]"),
            std::string::npos);
  const std::string nonlinear = (dir_ / "nl.json").string();
  ASSERT_EQ(Run(XTFC_NONLINEAR, "--mc_trajectories=0 --save_model=" + nonlinear).code, 0);
  r = Run(XTFC_EXPORT, "--model=" + nonlinear + " --output_dir=" + (dir_ / "nl").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("supply xtfc_input_matrix"), std::string::npos) << r.out;
  for (const std::string& bad :
       {"--model=" + nonlinear + " --input_matrix=constant", "--model=" + model + " --prefix=9x",
        "--model=" + model + " --input_matrix=maybe", "--model=" + (dir_ / "none.json").string(),
        std::string("--output_dir=x")}) {
    const fs::path out = dir_ / "bad";
    r = Run(XTFC_EXPORT, bad + (bad.find("output_dir") == std::string::npos
                                    ? " --output_dir=" + out.string() : ""));
    EXPECT_EQ(r.code, 1) << bad << "\n" << r.err;
    EXPECT_EQ(r.err.rfind("error: --", 0), 0u) << r.err;
    EXPECT_FALSE(fs::exists(out)) << bad;
  }
}

// A driver exports its own problem's saved models as xtfc_export does, a user's too (the chain,
// which xtfc_export cannot know); the export flags are refused where nothing is exported.
TEST_F(DriverTest, DriverExportsItsSavedModel) {
  const std::string model = (dir_ / "nl.json").string();
  ASSERT_EQ(Run(XTFC_NONLINEAR, "--mc_trajectories=0 --save_model=" + model).code, 0);
  Result r = Run(XTFC_NONLINEAR, "--model=" + model + " --export_c --prefix=ctl --output_dir=" +
                                     (dir_ / "a").string());
  ASSERT_EQ(r.code, 0) << r.err;
  r = Run(XTFC_EXPORT, "--model=" + model + " --prefix=ctl --output_dir=" + (dir_ / "b").string());
  ASSERT_EQ(r.code, 0) << r.err;
  for (const char* file : {"ctl.h", "ctl.c"}) {
    EXPECT_FALSE(Slurp(dir_ / "a" / file).empty());
    EXPECT_EQ(Slurp(dir_ / "a" / file), Slurp(dir_ / "b" / file)) << file;
  }
  const std::string chain = (dir_ / "chain.json").string();
  ASSERT_EQ(Run(XTFC_CHAIN, "--oscillators=2 --hardening=0 --mc_trajectories=0 --save_model=" +
                                chain).code, 0);
  r = Run(XTFC_CHAIN, "--model=" + chain + " --export_c --output_dir=" + (dir_ / "c").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(Slurp(dir_ / "c" / "xtfc.h").find("int xtfc_policy(const double x[4], double u[1]"),
            std::string::npos);
  EXPECT_NE(Slurp(dir_ / "c" / "xtfc.h").find("problem chain, 4 states"), std::string::npos);
  const struct {
    std::string binary, args, expect;
  } cases[] = {
      {XTFC_NONLINEAR, "--export_c --output_dir=" + (dir_ / "d").string(), "--export_c: exports"},
      {XTFC_NONLINEAR, "--prefix=p --mc_trajectories=0", "--prefix: exports a saved model"},
      {XTFC_NONLINEAR, "--model=" + model + " --export_c", "--output_dir: required"},
      {XTFC_NONLINEAR, "--model=" + model + " --export_c --verify_starts=3 --output_dir=" +
                           (dir_ / "d").string(), "--export_c: exports the model"},
      {XTFC_NONLINEAR, "--model=" + model + " --export_c --prefix=9 --output_dir=" +
                           (dir_ / "d").string(), "--prefix"},
      {XTFC_EVAL, "--model=" + model + " --points=x.csv --export_c",
       "--export_c: xtfc_eval does not export; xtfc_export --model=M"},
      {XTFC_VERIFY, "--model=" + model + " --prefix=p", "--prefix: xtfc_verify does not export"},
  };
  for (const auto& c : cases) {
    r = Run(c.binary, c.args);
    EXPECT_EQ(r.code, 1) << c.args << ": " << r.err;
    EXPECT_EQ(r.err.rfind("error: " + c.expect, 0), 0u) << c.args << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "d")) << c.args;
  }
}

// xtfc_verify checks a saved model; xtfc_eval warns about states outside its training box.
TEST_F(DriverTest, VerifyAndEvalSavedModel) {
  const std::string model = (dir_ / "m.json").string();
  Result r = Run(XTFC_NONLINEAR, "--mc_trajectories=0 --save_model=" + model);
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json saved = nlohmann::json::parse(Slurp(model));
  EXPECT_EQ(saved["training_box"]["lower"][0], -1.0);

  const fs::path out = dir_ / "verified";
  r = Run(XTFC_VERIFY, "--model=" + model + " --num_starts=5 --output_dir=" + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("verified           5"), std::string::npos) << r.out;
  const nlohmann::json j = nlohmann::json::parse(Slurp(out / "verification.json"));
  EXPECT_EQ(j["verified"], 5);
  EXPECT_LE(j["max_value_error"].get<double>(), 1e-6);
  EXPECT_EQ(std::count(std::istreambuf_iterator<char>(std::ifstream(out / "verification.csv").rdbuf()),
                       std::istreambuf_iterator<char>(), '\n'),
            6);

  std::ofstream(dir_ / "starts.csv") << "x1,x2\n0.5,0.5\n2,0\n";
  r = Run(XTFC_VERIFY, "--model=" + model + " --starts=" + (dir_ / "starts.csv").string());
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: 1 of 2 states lie outside the model's training box"),
            std::string::npos) << r.err;
  r = Run(XTFC_EVAL, "--model=" + model + " --points=" + (dir_ / "starts.csv").string());
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: 1 of 2 states lie outside the model's training box"),
            std::string::npos) << r.err;

  for (const std::string& args : {std::string("--num_starts=5"),
                                  "--model=" + model + " --num_starts=0",
                                  "--model=" + model + " --threads=0",
                                  "--model=" + model + " --tolerance=2",
                                  "--model=" + model + " --starts=/no/such.csv"}) {
    r = Run(XTFC_VERIFY, args);
    EXPECT_EQ(r.code, 1) << args << ": " << r.err;
    EXPECT_EQ(r.err.rfind("error: --", 0), 0u) << args << ": " << r.err;
  }
}

}  // namespace

