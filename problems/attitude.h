// Rigid-body attitude and rate together: six states, three torques.
//
//   s' = 1/4 [(1 - s.s) w + 2 s cross w + 2 (s.w) s],   w' = J^-1 (u - w cross (J w)),
//   cost int x^T Q x + u^T R u dt,   x = (s, w),
//
// s the modified Rodrigues parameters of the body attitude (s = tan(theta/4) e for a rotation by
// theta about the unit axis e; s = 0 is the target attitude), w the body rates [rad/s], u the
// torque [N m], J the inertia [kg m^2]. Defaults: the detumbling problem's J, Q = I, R = I, s in
// [-0.3, 0.3]^3 (rotations up to ~65 degrees about each axis, ~110 at the corners), w in
// [-0.1, 0.1]^3, no torque limit. The kinematics couple attitude and rate nonlinearly and no
// choice of Q and R makes V quadratic: there is no closed form, so the driver's answer is checked
// by the trajectory-optimisation verifier (--verify_starts).
//
// MRPs are singular at theta = 2 pi only, and no shadow-set switch is made: the closed loops from
// the domain stay well inside |s| < 1 (their states reach |s_i| ~ 0.46).

#ifndef XTFC_PROBLEMS_ATTITUDE_H_
#define XTFC_PROBLEMS_ATTITUDE_H_

#include "Eigen/Core"
#include "Eigen/LU"
#include "problems/detumbling.h"
#include "xtfc/control.h"
#include "xtfc/problem.h"

namespace xtfc {

struct Attitude {
  static constexpr int kNumStates = 6;
  static constexpr int kNumControls = 3;

  Attitude() : inertia(PaperInertia()) {
    UpdateInverse();
    domain.lower << -0.3, -0.3, -0.3, -0.1, -0.1, -0.1;
    domain.upper << 0.3, 0.3, 0.3, 0.1, 0.1, 0.1;
  }

  // Call after changing inertia.
  void UpdateInverse() { inertia_inverse = inertia.inverse(); }

  Eigen::Matrix3d inertia;
  Eigen::Matrix3d inertia_inverse;
  Eigen::Matrix<double, 6, 1> state_weight = Eigen::Matrix<double, 6, 1>::Ones();  // diag Q
  Eigen::Matrix3d control_weight = Eigen::Matrix3d::Identity();
  Box<6> domain;
  ControlLimits<3> control_limits;

  void DeclareParameters(ParameterList* p) { DeclareRigidBodyParameters(this, p); }

  // The solver settings xtfc_attitude starts from (flag, value); the command line overrides them.
  std::vector<std::pair<std::string, std::string>> DriverDefaults() const {
    return {
        // The detumbling problem's time scale: the rates decay in ~20 s, the attitude follows.
        {"horizon", "200"},
        // The size and scale whose verified closed loop stayed near the optimum and below LQR
        // from every start, which smaller sizes and the six-state default scale did not (README,
        // "Attitude: six states").
        {"num_hidden", "500"},
        {"num_points", "5000"},
        {"weight_scale", "0.5"},
    };
  }

  template <typename T>
  void Drift(const T* x, T* a) const {
    const T* s = x;
    const T* w = x + 3;
    const T ss = s[0] * s[0] + s[1] * s[1] + s[2] * s[2];
    const T sw = s[0] * w[0] + s[1] * w[1] + s[2] * w[2];
    const T sxw[3] = {s[1] * w[2] - s[2] * w[1], s[2] * w[0] - s[0] * w[2],
                      s[0] * w[1] - s[1] * w[0]};
    for (int i = 0; i < 3; ++i) a[i] = 0.25 * ((1.0 - ss) * w[i] + 2.0 * sxw[i] + 2.0 * sw * s[i]);
    TorqueFreeRates(inertia, inertia_inverse, w, a + 3);
  }
  template <typename T>
  void InputMatrix(const T* /*x*/, T* b) const {
    for (int i = 0; i < 3; ++i) {
      for (int k = 0; k < 3; ++k) {
        b[i * 3 + k] = T(0.0);
        b[(3 + i) * 3 + k] = T(inertia_inverse(i, k));
      }
    }
  }
  template <typename T>
  T StateCost(const T* x) const {
    T r = T(0.0);
    for (int i = 0; i < 6; ++i) r += state_weight[i] * x[i] * x[i];
    return r;
  }
};

}  // namespace xtfc

#endif  // XTFC_PROBLEMS_ATTITUDE_H_
