// The learned feedback controller: u(x) = argmin_u Vx(x)^T B(x) u + g(u), from a problem and a
// trained value model. Copies both, so it stays valid on its own (e.g. inside an ODE right-hand
// side or after the solver's buffers are gone).
//
//   xtfc::Policy<MyProblem> policy(problem, model);
//   double u[MyProblem::kNumControls];
//   policy.Control(x, u);

#ifndef XTFC_POLICY_H_
#define XTFC_POLICY_H_

#include "xtfc/control.h"
#include "xtfc/problem.h"
#include "xtfc/value_model.h"

namespace xtfc {

template <typename Problem>
class Policy {
 public:
  static constexpr int kNumStates = Problem::kNumStates;
  static constexpr int kNumControls = Problem::kNumControls;

  Policy(const Problem& problem, const ValueModel& model)
      : problem_(problem), model_(model), law_(MakeControlLaw(problem)) {}

  const Problem& problem() const { return problem_; }
  const ValueModel& model() const { return model_; }
  const ControlLaw<kNumControls>& law() const { return law_; }

  double Value(const double* x) const { return model_.Value(x); }
  void Gradient(const double* x, double* vx) const { model_.Gradient(x, vx); }

  // u(x); T may be a Jet in x.
  template <typename T>
  void Control(const T* x, T* u) const {
    T vx[kNumStates];
    model_.Gradient(x, vx);
    ControlFromGradient(x, vx, u);
  }

  // u for a given Vx at x.
  template <typename T>
  void ControlFromGradient(const T* x, const T* vx, T* u) const {
    T b[kNumStates * kNumControls];
    problem_.InputMatrix(x, b);
    T p[kNumControls];
    for (int k = 0; k < kNumControls; ++k) {
      p[k] = T(0.0);
      for (int i = 0; i < kNumStates; ++i) p[k] += b[i * kNumControls + k] * vx[i];
    }
    law_.Minimize(p, u);
  }

  // The closed loop x' = A(x) + B(x) u(x).
  template <typename T>
  void ClosedLoop(const T* x, T* xdot) const {
    T u[kNumControls];
    Control(x, u);
    T b[kNumStates * kNumControls];
    problem_.InputMatrix(x, b);
    problem_.Drift(x, xdot);
    for (int i = 0; i < kNumStates; ++i) {
      for (int k = 0; k < kNumControls; ++k) xdot[i] += b[i * kNumControls + k] * u[k];
    }
  }

 private:
  Problem problem_;
  ValueModel model_;
  ControlLaw<kNumControls> law_;
};

}  // namespace xtfc

#endif  // XTFC_POLICY_H_
