// xtfc_pendulum: Problem 3 of the paper, the torque-limited inverted pendulum.
//
//   xtfc_pendulum [--mass=1 --length=0.5 --inertia_com=0.0833 --gravity=9.81]
//                 [--q_diag=1,1 --control_weight=1 --u_max=8] [solver flags]

#include "problems/driver.h"
#include "problems/problem_flags.h"

int main(int argc, char** argv) {
  // The paper's figure: the value contour with Monte Carlo phase trajectories.
  xtfc::driver::SetDefault("mc_trajectories", "200");
  // The smooth tanh limit: with the clipped one the Hamiltonian has kinks that random smooth
  // features fit badly (HJB residual rms ~0.1 against ~0.004, and some Monte Carlo starts fail).
  // These sizes and scales came out best in a sweep (README).
  xtfc::driver::SetDefault("control_limit", "tanh");
  xtfc::driver::SetDefault("num_hidden", "200");
  xtfc::driver::SetDefault("num_points", "2000");
  xtfc::driver::SetDefault("weight_scale", "1");
  xtfc::driver::SetDefault("bias_scale", "1");
  // Undamped policy-iteration steps from the LQR start land far from the answer here (most of the
  // domain saturates, so the LQR value is a poor start); the trust region's LM is the safer path.
  xtfc::driver::SetDefault("policy_iterations", "0");
  xtfc::driver::Init(
      "Learns the optimal feedback controller of the torque-limited inverted pendulum (the "
      "paper's Problem 3) from the HJB equation with X-TFC and Ceres.\n"
      "Usage: xtfc_pendulum [flags]",
      &argc, &argv);
  xtfc::Pendulum problem;
  std::string error;
  if (!xtfc::driver::BuildProblem(&problem, &error)) return xtfc::driver::Fail(error);
  return xtfc::driver::Run("pendulum", problem);
}
