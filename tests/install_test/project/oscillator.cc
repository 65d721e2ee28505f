// A user's own problem, solved through xtfc's installed public API.
//
// A damped nonlinear oscillator whose input gain grows with the displacement,
//   x1' = -x1 + x2,   x2' = -x1 - x2 + (1 + x1^2) u,
// with the running cost r(x) = 2 (x1^2 + x2^2) + x2^2 (1 + x1^2)^2 and u^2: built backwards
// from V*(x) = x1^2 + x2^2 (then u* = -x2 (1 + x1^2)), so the answer is known exactly.
#include <cmath>
#include <iostream>

#include "xtfc/xtfc.h"

struct Oscillator {
  static constexpr int kNumStates = 2;
  static constexpr int kNumControls = 1;

  Eigen::Matrix<double, 1, 1> control_weight = Eigen::Matrix<double, 1, 1>::Identity();
  xtfc::Box<2> domain;  // [-1, 1]^2

  template <typename T>
  void Drift(const T* x, T* a) const {
    a[0] = -x[0] + x[1];
    a[1] = -x[0] - x[1];
  }
  template <typename T>
  void InputMatrix(const T* x, T* b) const {  // n x m, row-major
    b[0] = T(0.0);
    b[1] = 1.0 + x[0] * x[0];
  }
  template <typename T>
  T StateCost(const T* x) const {
    const T g = 1.0 + x[0] * x[0];
    return 2.0 * (x[0] * x[0] + x[1] * x[1]) + x[1] * x[1] * g * g;
  }
  bool ExactValue(const double* x, double* v) const {
    *v = x[0] * x[0] + x[1] * x[1];
    return true;
  }
  bool ExactControl(const double* x, double* u) const {
    u[0] = -x[1] * (1.0 + x[0] * x[0]);
    return true;
  }
};

int main() {
  const Oscillator problem;
  xtfc::SolverOptions options;  // LQR warm start, then Levenberg-Marquardt
  xtfc::ValueModel model;
  xtfc::SolverSummary summary;
  if (!xtfc::Solve(problem, options, &model, &summary)) {
    std::cerr << "solve failed: " << summary.message << "\n";
    return 1;
  }
  std::cout << summary.BriefReport() << "\n";

  // Held-out check: the 101 x 101 grid, never used for training.
  const xtfc::PointMatrix grid =
      xtfc::ValidationPoints(problem.domain.lower, problem.domain.upper, /*seed=*/1);
  const xtfc::ValidationReport report = xtfc::Validate(problem, model, grid);
  const xtfc::StabilityReport stability = xtfc::CheckStability(problem, model);
  std::cout << "max |V - V*| = " << report.max_abs_value_error
            << ", max |u - u*| = " << report.max_abs_control_error
            << ", stabilising: " << (stability.stabilising ? "yes" : "no") << "\n";

  // Use the controller.
  const xtfc::Policy<Oscillator> policy(problem, model);
  const double x[2] = {0.5, -0.25};
  double u[1];
  policy.Control(x, u);
  std::cout << "u(0.5, -0.25) = " << u[0] << " (exact " << -x[1] * (1 + x[0] * x[0]) << ")\n";

  const bool ok = report.max_abs_value_error <= 1e-6 && report.max_abs_control_error <= 1e-5 &&
                  stability.stabilising;
  return ok ? 0 : 1;
}
