#include "problems/problem_flags.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <vector>

#include "gflags/gflags.h"
#include "xtfc/cli.h"

DECLARE_string(control_weight);

// Problem 1.
DEFINE_double(state_weight, 0.5, "Double integrator: q in r(x) = q x^T x (the paper: 1/2).");
// Problem 3.
DEFINE_double(mass, 1.0, "Pendulum: mass m [kg].");
DEFINE_double(length, 0.5, "Pendulum: distance d of the centre of mass from the hinge [m].");
DEFINE_double(inertia_com, 1.0 / 12.0, "Pendulum: inertia I about the centre of mass [kg m^2].");
DEFINE_double(gravity, 9.81, "Pendulum: gravity g [m/s^2].");
// Problems 3 and 4.
DEFINE_string(q_diag, "", "Pendulum, detumbling, attitude: diagonal of Q, n comma-separated "
                          "values (default: ones).");
// The six-state exact family.
DEFINE_double(quartic, 1.0, "Exact6: k in V* = y + k y^2 / 4, y = x^T P0 x (0: quadratic V*).");
DEFINE_double(input_variation, 0.0, "Exact6: b in B(x) = B0 (1 + b x1^2) (0: constant B).");
DEFINE_uint64(family_seed, 1, "Exact6: seed of P0, S and B0.");
// Problem 4 and the attitude problem.
DEFINE_string(r_diag, "", "Detumbling, attitude: diagonal of R, 3 comma-separated values "
                          "(default: ones; --control_weight sets a full R).");
DEFINE_string(inertia, "", "Detumbling, attitude: inertia matrix J, 9 numbers row-major [kg m^2] "
                           "(default: the paper's).");

namespace xtfc::cli {

// Each problem's own parameters, defined above. A driver accepts only its own problem's: with
// every problem's flags linked into every binary, "xtfc_double_integrator --mass=-5" would
// otherwise run, ignore the mass and record it in the saved model.
const std::vector<std::string>& OwnParameters(const std::string& problem) {
  static const std::map<std::string, std::vector<std::string>> kParameters = {
      {"double_integrator", {"state_weight"}},
      {"nonlinear", {}},
      {"pendulum", {"mass", "length", "inertia_com", "gravity", "q_diag"}},
      {"detumbling", {"q_diag", "r_diag", "inertia"}},
      {"attitude", {"q_diag", "r_diag", "inertia"}},
      {"exact6", {"quartic", "input_variation", "family_seed"}}};
  static const std::vector<std::string> kNone;
  const auto it = kParameters.find(problem);
  return it == kParameters.end() ? kNone : it->second;
}

std::vector<std::string> AllOwnParameters() {
  std::vector<std::string> all;
  for (const std::string& problem : ProblemNames()) {
    for (const std::string& name : OwnParameters(problem)) {
      if (std::find(all.begin(), all.end(), name) == all.end()) all.push_back(name);
    }
  }
  return all;
}

namespace {

bool Contains(const std::vector<std::string>& names, const std::string& name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

// Another problem's parameter set away from its default is an error, not something to ignore.
bool RejectForeignParameters(const std::string& problem, std::string* error) {
  const std::vector<std::string>& own = OwnParameters(problem);
  for (const std::string& name : AllOwnParameters()) {
    gflags::CommandLineFlagInfo info;
    if (Contains(own, name) || !gflags::GetCommandLineFlagInfo(name.c_str(), &info) ||
        info.current_value == info.default_value) {
      continue;
    }
    *error = "--" + name + ": not a parameter of the " + problem + " problem";
    return false;
  }
  return true;
}

bool Positive(const char* flag, double value, std::string* error) {
  if (std::isfinite(value) && value > 0) return true;
  *error = std::string("--") + flag + ": must be positive and finite";
  return false;
}

// A comma-separated list of `size` positive numbers.
bool PositiveList(const char* flag, const std::string& text, int size, Eigen::VectorXd* values,
                  std::string* error) {
  if (!ParseVectorFlag(flag, text, size, false, values, error)) return false;
  if (!(values->allFinite() && values->minCoeff() > 0)) {
    *error = std::string("--") + flag + ": values must be positive and finite";
    return false;
  }
  return true;
}

}  // namespace

void SetDriverDefaults(const std::string& problem) {
  if (problem == "pendulum") {
    // The paper's figure: the value contour with Monte Carlo phase trajectories.
    SetDefault("mc_trajectories", "200");
    // The smooth tanh limit: with the clipped one the Hamiltonian has kinks that random smooth
    // features fit badly (HJB residual rms ~0.1 against ~0.004, and some Monte Carlo starts
    // fail). The scales came out best in a sweep (README); with the rollout fit 300 x 3000
    // verified better than 200 x 2000 under both limits, within the solve-time aim.
    SetDefault("control_limit", "tanh");
    SetDefault("num_hidden", "300");
    SetDefault("num_points", "3000");
    SetDefault("weight_scale", "1");
    SetDefault("bias_scale", "1");
    // Undamped policy-iteration steps from the LQR start land far from the answer here (most of
    // the domain saturates, so the LQR value is a poor start); the trust region's LM is safer.
    SetDefault("policy_iterations", "0");
    // Under either limit the fit cannot reach zero and, unbounded, its weights grow until they
    // cancel (max |beta| 1.6e13, V rounding 0.016); this lambda bounds them at ~1e10 and, with
    // the rollout fit, gave the best verified V under tanh (README, "Accuracy where no closed
    // form exists"). BuildProblem raises it under the clip.
    SetDefault("regularization", "1e-28");
  } else if (problem == "detumbling") {
    // Body rates decay with time constant ~J / k ~ 20 s: 200 s brings |x| from 1.7 below 1e-3.
    SetDefault("horizon", "200");
    // Where V is not the LQR value (Q R not a multiple of I, or a torque limit) the fit is
    // capacity-bound: against the verifier, 600 neurons at scale 2 with relative residual
    // weights had 2-4x smaller V errors than 300 at 0.5, and fewer starts worse than LQR
    // (README, "Accuracy where no closed form exists"). Where V is the LQR value the Hessian
    // constraint holds it with beta = 0, at any size.
    SetDefault("num_hidden", "600");
    SetDefault("num_points", "6000");
    SetDefault("weight_scale", "2");
    SetDefault("residual_weighting", "relative");
    // From the LQR start (exact here when Q R = k^2 I) the whitened Jacobian stays close to
    // orthonormal, so CGNR needs few products and beats the normal equations at every size
    // measured (README, "Spacecraft detumbling at the paper's size").
    SetDefault("linear_solver", "cgnr");
  } else if (problem == "attitude") {
    // The detumbling problem's time scale: the rates decay in ~20 s, the attitude follows.
    SetDefault("horizon", "200");
    // The size and scale whose verified closed loop stayed near the optimum and below LQR from
    // every start, which smaller sizes and the six-state default scale did not (README,
    // "Attitude: six states").
    SetDefault("num_hidden", "500");
    SetDefault("num_points", "5000");
    SetDefault("weight_scale", "0.5");
  }
}


bool BuildProblem(DoubleIntegrator* problem, std::string* error) {
  if (!RejectForeignParameters("double_integrator", error)) return false;
  if (!Positive("state_weight", FLAGS_state_weight, error)) return false;
  problem->state_weight = FLAGS_state_weight;
  return ApplyProblemFlags(problem, error);
}

bool BuildProblem(Nonlinear* problem, std::string* error) {
  if (!RejectForeignParameters("nonlinear", error)) return false;
  return ApplyProblemFlags(problem, error);
}

bool BuildProblem(Pendulum* problem, std::string* error) {
  if (!RejectForeignParameters("pendulum", error)) return false;
  if (!Positive("mass", FLAGS_mass, error) || !Positive("length", FLAGS_length, error) ||
      !Positive("gravity", FLAGS_gravity, error)) {
    return false;
  }
  if (!(std::isfinite(FLAGS_inertia_com) && FLAGS_inertia_com >= 0)) {
    *error = "--inertia_com: must be non-negative and finite";
    return false;
  }
  problem->mass = FLAGS_mass;
  problem->length = FLAGS_length;
  problem->inertia = FLAGS_inertia_com;
  problem->gravity = FLAGS_gravity;
  if (!FLAGS_q_diag.empty()) {
    Eigen::VectorXd q;
    if (!PositiveList("q_diag", FLAGS_q_diag, 2, &q, error)) return false;
    problem->state_weight = q;
  }
  if (!ApplyProblemFlags(problem, error)) return false;
  // Under the clip the kinks leave a larger residual, and a firmer bound on the weights gave the
  // better verified V and closed loop (README, "Accuracy where no closed form exists").
  gflags::CommandLineFlagInfo info;
  if (problem->control_limits.type == ControlLimitType::kClip &&
      gflags::GetCommandLineFlagInfo("regularization", &info) && info.is_default) {
    SetDefault("regularization", "1e-24");
  }
  return true;
}

namespace {

// --inertia, --q_diag (n values) and --r_diag of a rigid body's problem.
template <typename Body>
bool ApplyRigidBodyFlags(Body* problem, std::string* error) {
  Eigen::VectorXd values;
  if (!FLAGS_inertia.empty()) {
    std::string reason;
    if (!ParseVectorFlag("inertia", FLAGS_inertia, 9, false, &values, error)) return false;
    problem->inertia = Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(values.data());
    if (!internal::ValidateControlWeight(problem->inertia, &reason)) {
      // The same test as for R: an inertia matrix is symmetric positive definite.
      *error = "--inertia: " + reason.replace(0, std::string("control weight R").size(),
                                              "the inertia matrix");
      return false;
    }
    problem->UpdateInverse();
  }
  if (!FLAGS_q_diag.empty()) {
    if (!PositiveList("q_diag", FLAGS_q_diag, Body::kNumStates, &values, error)) return false;
    problem->state_weight = values;
  }
  if (!FLAGS_r_diag.empty()) {
    if (!FLAGS_control_weight.empty()) {
      *error = "--r_diag: give either --r_diag or --control_weight, not both";
      return false;
    }
    if (!PositiveList("r_diag", FLAGS_r_diag, 3, &values, error)) return false;
    problem->control_weight = Eigen::Vector3d(values[0], values[1], values[2]).asDiagonal();
  }
  return ApplyProblemFlags(problem, error);
}

}  // namespace

bool BuildProblem(Detumbling* problem, std::string* error) {
  if (!RejectForeignParameters("detumbling", error)) return false;
  return ApplyRigidBodyFlags(problem, error);
}

bool BuildProblem(ExactFamily6* problem, std::string* error) {
  if (!RejectForeignParameters("exact6", error)) return false;
  if (!(std::isfinite(FLAGS_quartic) && FLAGS_quartic >= 0)) {
    *error = "--quartic: must be non-negative and finite";
    return false;
  }
  if (!(std::isfinite(FLAGS_input_variation) && FLAGS_input_variation >= 0)) {
    *error = "--input_variation: must be non-negative and finite";
    return false;
  }
  problem->quartic = FLAGS_quartic;
  problem->input_variation = FLAGS_input_variation;
  problem->Draw(FLAGS_family_seed);
  return ApplyProblemFlags(problem, error);
}

bool BuildProblem(Attitude* problem, std::string* error) {
  if (!RejectForeignParameters("attitude", error)) return false;
  return ApplyRigidBodyFlags(problem, error);
}

}  // namespace xtfc::cli
