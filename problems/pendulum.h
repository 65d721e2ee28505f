// Problem 3 of the paper: the torque-limited inverted pendulum.
//
//   x1' = x2,   x2' = a2 sin x1 + b2 u,   a2 = m d g / (I + m d^2),   b2 = 1 / (I + m d^2),
//   cost int x^T Q x + R u^2 dt,   |u| <= u_max,
//
// x1 the angle from the upright [rad], x2 the rate [rad/s], u the hinge torque [N m]; m the mass,
// d the distance of the centre of mass from the hinge, I the inertia about the centre of mass.
// Defaults (the paper's): m = 1 kg, d = 0.5 m, I = 1/12 kg m^2, g = 9.81 m/s^2 (a2 = 14.715,
// b2 = 3), Q = I, R = 1, u_max = 8 N m, x1 in [-pi/2, pi/2], x2 in [-2, 2]. No exact solution.

#ifndef XTFC_PROBLEMS_PENDULUM_H_
#define XTFC_PROBLEMS_PENDULUM_H_

#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "xtfc/control.h"
#include "xtfc/parameters.h"
#include "xtfc/problem.h"

namespace xtfc {

struct Pendulum {
  static constexpr int kNumStates = 2;
  static constexpr int kNumControls = 1;

  Pendulum() {
    domain.lower << -M_PI / 2, -2.0;
    domain.upper << M_PI / 2, 2.0;
    control_limits.type = ControlLimitType::kClip;  // the paper's; xtfc_pendulum uses tanh
    control_limits.lower[0] = -8.0;
    control_limits.upper[0] = 8.0;
  }

  double mass = 1.0;        // m [kg]
  double length = 0.5;      // d [m]
  double inertia = 1.0 / 12.0;  // I [kg m^2]
  double gravity = 9.81;    // g [m/s^2]
  Eigen::Vector2d state_weight = Eigen::Vector2d::Ones();  // diag Q
  Eigen::Matrix<double, 1, 1> control_weight = Eigen::Matrix<double, 1, 1>::Identity();
  Box<2> domain;
  ControlLimits<1> control_limits;

  void DeclareParameters(ParameterList* p) {
    p->Number("mass", &mass, "Mass m [kg].", Positive());
    p->Number("length", &length, "Distance d of the centre of mass from the hinge [m].",
              Positive());
    p->Number("inertia_com", &inertia, "Inertia I about the centre of mass [kg m^2].",
              NonNegative());
    p->Number("gravity", &gravity, "Gravity g [m/s^2].", Positive());
    p->Numbers("q_diag", &state_weight, "Diagonal of Q, 2 comma-separated values.", Positive());
  }

  // The solver settings xtfc_pendulum starts from (flag, value); the command line overrides them.
  std::vector<std::pair<std::string, std::string>> DriverDefaults() const {
    const bool clip = control_limits.type == ControlLimitType::kClip;
    const bool limited = control_limits.type != ControlLimitType::kNone;
    return {
        // Under either limit V has a kink or a steep bend where the bound switches, which the
        // spline basis resolves and smooth features do not; without one V is smooth and the
        // neurons fit it closer (README, "The spline basis"). The neurons' settings below stand
        // for --basis=neurons.
        {"basis", limited ? "spline" : "neurons"},
        // The paper's figure: the value contour with Monte Carlo phase trajectories.
        {"mc_trajectories", "200"},
        // The smooth tanh limit: with the clipped one the Hamiltonian has kinks that random
        // smooth features fit slowly, and the HJB residual stays above 1% of the running cost.
        // The sizes came out best in a sweep against the verifier, and the scale over eight
        // seeds under either limit (README, "Accuracy where no closed form exists").
        {"control_limit", "tanh"},
        {"num_hidden", "300"},
        {"num_points", "3000"},
        {"weight_scale", "2"},
        {"bias_scale", "1"},
        // Under the clip the residual that remains where a bound becomes active is worth less
        // against the rollout values.
        {"rollout_weight", clip ? "1000" : "100"},
        // Undamped policy-iteration steps from the LQR start land far from the answer here
        // (most of the domain saturates, so the LQR value is a poor start); LM is safer.
        {"policy_iterations", "0"},
        // Under either limit the fit cannot reach zero and, unbounded, its weights grow until
        // they cancel; lambda bounds them. Under the clip the kinks leave a larger residual, and
        // the firmer bound gave the better verified V and closed loop (README).
        {"regularization", clip ? "1e-24" : "1e-28"},
    };
  }

  double a2() const { return mass * length * gravity / (inertia + mass * length * length); }
  double b2() const { return 1.0 / (inertia + mass * length * length); }

  template <typename T>
  void Drift(const T* x, T* a) const {
    using std::sin;
    a[0] = x[1];
    a[1] = a2() * sin(x[0]);
  }
  template <typename T>
  void InputMatrix(const T* /*x*/, T* b) const {
    b[0] = T(0.0);
    b[1] = T(b2());
  }
  template <typename T>
  T StateCost(const T* x) const {
    return state_weight[0] * x[0] * x[0] + state_weight[1] * x[1] * x[1];
  }
};

}  // namespace xtfc

#endif  // XTFC_PROBLEMS_PENDULUM_H_
