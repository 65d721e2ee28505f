// The learned feedback controller: u(x) = argmin_u Vx(x)^T B(x) u + g(u), from a problem and a
// trained value model. Copies both, so it stays valid on its own (e.g. inside an ODE right-hand
// side or after the solver's buffers are gone).
//
//   xtfc::Policy<MyProblem> policy(problem, model);
//   double u[MyProblem::kNumControls];
//   policy.Control(x, u);
//   const double v = policy.Evaluate(x, u);          // V and u in one pass over the neurons
//   policy.EvaluateBatch(states, &values, &controls);  // n x K states, threads optional

#ifndef XTFC_POLICY_H_
#define XTFC_POLICY_H_

#include <algorithm>
#include <thread>
#include <vector>

#include "Eigen/Core"
#include "xtfc/control.h"
#include "xtfc/folded_value.h"
#include "xtfc/problem.h"
#include "xtfc/value_model.h"

namespace xtfc {

template <typename Problem>
class Policy {
 public:
  static constexpr int kNumStates = Problem::kNumStates;
  static constexpr int kNumControls = Problem::kNumControls;

  Policy(const Problem& problem, const ValueModel& model)
      : problem_(problem),
        model_(model),
        law_(MakeControlLaw(problem)),
        folded_(model.is_spline() ? FoldedValue() : FoldedValue(model)) {}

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

  // V(x) and u(x) (and grad V into vx unless null) in one pass over the neurons: what a
  // controller in a loop calls. Agrees with Value() and Control() to rounding: eps times
  // ValueModel::RoundingScale, which is large only where the weights cancel. (A spline model is
  // local already: its V and gradient touch 4^n coefficients each.)
  double Evaluate(const double* x, double* u, double* vx = nullptr) const {
    double g[kNumStates];
    double v;
    if (model_.is_spline()) {
      v = model_.Value(x);
      model_.Gradient(x, g);
    } else {
      v = folded_.Evaluate(x, g);
    }
    ControlFromGradient(x, g, u);
    if (vx != nullptr) std::copy(g, g + kNumStates, vx);
    return v;
  }

  // The same for each column of states (n x K): values (K), controls (m x K) and, unless null,
  // gradients (n x K). num_threads split the columns; the results do not depend on it. (One
  // state at a time: the one-state pass is vectorised over the neurons, and faster per state
  // than matrix products over a batch whose activations go through Eigen's arrays.)
  void EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states, Eigen::VectorXd* values,
                     Eigen::MatrixXd* controls, Eigen::MatrixXd* gradients = nullptr,
                     int num_threads = 1) const {
    const int count = static_cast<int>(states.cols());
    values->resize(count);
    controls->resize(kNumControls, count);
    if (gradients != nullptr) gradients->resize(kNumStates, count);
    const int threads = std::max(1, std::min(num_threads, count / 256));
    auto range = [&](int begin, int end) {
      for (int c = begin; c < end; ++c) {
        (*values)[c] = Evaluate(states.col(c).data(), controls->col(c).data(),
                                gradients != nullptr ? gradients->col(c).data() : nullptr);
      }
    };
    if (threads == 1) {
      range(0, count);
      return;
    }
    std::vector<std::thread> workers;
    for (int t = 0; t < threads; ++t) {
      workers.emplace_back(range, count * t / threads, count * (t + 1) / threads);
    }
    for (std::thread& w : workers) w.join();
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
  FoldedValue folded_;
};

}  // namespace xtfc

#endif  // XTFC_POLICY_H_
