// A chain of K coupled nonlinear oscillators (2K states, one force at the free end) whose value
// function is known exactly, to measure what each added state costs.
//
// K unit masses in a line, the first tied to a wall; spring i joins mass i - 1 (the wall for
// i = 1) to mass i and stores kappa (d^2 / 2 + beta d^4 / 4), d = q_i - q_{i-1} (an FPU-beta, or
// hardening Duffing, spring). The state is x = (q_1..q_K, p_1..p_K) and the energy
//   H(x) = sum_i p_i^2 / 2 + kappa sum_i (d_i^2 / 2 + beta d_i^4 / 4).
// Built backwards like problems/exact_family.h: with g = grad H, symplectic S = [0 I; -I 0] and
// the drift A(x) = (S - c I) g (Hamilton's equations plus damping c on every coordinate),
//   q' = p - c dH/dq,   p' = -dH/dq - c p + b u,   u a force on mass K,
// and the running cost r(x) = c |g|^2 + (b p_K)^2 / 4 and u^2, the HJB holds with V* = H:
//   g . A + r - (B^T g)^2 / 4 = -c |g|^2 + r - (b p_K)^2 / 4 = 0 (g . S g = 0),
// and u* = -b p_K / 2 stabilises (dH/dt = -c |g|^2 - (b p_K)^2 / 2 < 0). beta = 0 makes V*
// quadratic. Exact with R = 1 and no force limit; otherwise the verifier is the check. Domain
// [-1, 1]^(2K).

#ifndef XTFC_PROBLEMS_CHAIN_H_
#define XTFC_PROBLEMS_CHAIN_H_

#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "xtfc/control.h"
#include "xtfc/parameters.h"
#include "xtfc/problem.h"

namespace xtfc {

template <int K>
struct Chain {
  static_assert(K >= 1, "a chain has at least one oscillator");
  static constexpr const char* kName = "chain";
  static constexpr int kNumOscillators = K;
  static constexpr int kNumStates = 2 * K;
  static constexpr int kNumControls = 1;

  double stiffness = 1.0;   // kappa
  double hardening = 1.0;   // beta: 0 makes V* quadratic
  double dissipation = 0.5; // c
  double input_gain = 1.0;  // b
  Eigen::Matrix<double, 1, 1> control_weight = Eigen::Matrix<double, 1, 1>::Identity();
  Box<kNumStates> domain;  // [-1, 1]^(2K)
  ControlLimits<1> control_limits;

  // The solver settings xtfc_chain starts from (flag, value); the command line overrides them.
  std::vector<std::pair<std::string, std::string>> DriverDefaults() const {
    // The long chains' slowest modes need far more than the CLI's 10 s to come home.
    return {{"horizon", "0"}};
  }

  void DeclareParameters(ParameterList* p) {
    // The length is the type's: recorded so that a saved model finds its instantiation, and
    // accepted only at K (xtfc_chain's main picks the instantiation from it).
    Parameter length;
    length.name = "oscillators";
    length.help = "Number of oscillators K (2K states).";
    length.get = [] { return std::to_string(K); };
    length.set = [](const std::string& text, std::string* reason) {
      if (text == std::to_string(K)) return true;
      *reason = "this chain has " + std::to_string(K) + " oscillators, got '" + text + "'";
      return false;
    };
    p->Add(std::move(length));
    p->Number("stiffness", &stiffness, "Spring stiffness kappa.", Positive());
    p->Number("hardening", &hardening,
              "Spring hardening beta (kappa (d^2/2 + beta d^4/4)); 0 makes the value quadratic.",
              NonNegative());
    p->Number("dissipation", &dissipation, "Damping c on every coordinate.", Positive());
  }

  template <typename T>
  void Drift(const T* x, T* a) const {
    T g[kNumStates];
    EnergyGradient(x, g);
    for (int i = 0; i < K; ++i) {
      a[i] = g[K + i] - dissipation * g[i];
      a[K + i] = -g[i] - dissipation * g[K + i];
    }
  }
  template <typename T>
  void InputMatrix(const T* /*x*/, T* b) const {
    for (int i = 0; i < kNumStates; ++i) b[i] = T(0.0);
    b[kNumStates - 1] = T(input_gain);
  }
  template <typename T>
  T StateCost(const T* x) const {
    T g[kNumStates];
    EnergyGradient(x, g);
    T r = T(0.0);
    for (int i = 0; i < kNumStates; ++i) r += dissipation * g[i] * g[i];
    const T force = input_gain * x[kNumStates - 1];
    return r + 0.25 * force * force;
  }

  bool ExactValue(const double* x, double* v) const {
    if (!Exact()) return false;
    *v = 0.0;
    for (int i = 0; i < K; ++i) {
      const double d = x[i] - (i > 0 ? x[i - 1] : 0.0);
      *v += 0.5 * x[K + i] * x[K + i] + stiffness * d * d * (0.5 + 0.25 * hardening * d * d);
    }
    return true;
  }
  bool ExactControl(const double* x, double* u) const {
    if (!Exact()) return false;
    u[0] = -0.5 * input_gain * x[kNumStates - 1];
    return true;
  }

 private:
  bool Exact() const {
    return control_limits.type == ControlLimitType::kNone && control_weight(0, 0) == 1.0;
  }
  // g = grad H: spring i pulls mass i back with f_i = kappa (d_i + beta d_i^3) and mass i - 1
  // forward with the same force.
  template <typename T>
  void EnergyGradient(const T* x, T* g) const {
    T previous_force = T(0.0);
    for (int i = K - 1; i >= 0; --i) {
      const T d = x[i] - (i > 0 ? x[i - 1] : T(0.0));
      const T force = stiffness * d * (1.0 + hardening * d * d);
      g[i] = force - previous_force;
      previous_force = force;
      g[K + i] = x[K + i];
    }
  }
};

}  // namespace xtfc

#endif  // XTFC_PROBLEMS_CHAIN_H_
