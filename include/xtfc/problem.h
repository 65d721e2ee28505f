// What xtfc asks of an optimal control problem, and the checks and linearisation built on it.
//
// A problem is a plain struct, no base class (see problems/double_integrator.h):
//
//   struct MyProblem {
//     static constexpr int kNumStates = 2;    // n
//     static constexpr int kNumControls = 1;  // m
//     // A(x): n values.
//     template <typename T> void Drift(const T* x, T* a) const;
//     // B(x): n x m, row-major: b[i * kNumControls + k] = B_ik.
//     template <typename T> void InputMatrix(const T* x, T* b) const;
//     // r(x) >= 0 with r(0) = 0.
//     template <typename T> T StateCost(const T* x) const;
//     Eigen::Matrix<double, kNumControls, kNumControls> control_weight;  // R, SPD
//     xtfc::Box<kNumStates> domain;                                      // training box, holds 0
//     // Optional:
//     xtfc::ControlLimits<kNumControls> control_limits;
//     bool ExactValue(const double* x, double* v) const;    // false: unknown for these parameters
//     bool ExactControl(const double* x, double* u) const;
//   };
//
// T is double or a ceres::Jet; write the maths with unqualified sin/exp after `using std::sin;`
// so that Jets find their overloads. The dynamics are x' = A(x) + B(x) u, the running cost
// r(x) + g(u) with g(u) = u^T R u (or the tanh-limit cost, see control.h), and the origin must be
// an equilibrium: A(0) = 0.

#ifndef XTFC_PROBLEM_H_
#define XTFC_PROBLEM_H_

#include <cmath>
#include <sstream>
#include <string>
#include <type_traits>
#include <utility>

#include "Eigen/Core"
#include "Eigen/Eigenvalues"
#include "ceres/jet.h"
#include "xtfc/control.h"
#include "xtfc/lqr.h"

namespace xtfc {

template <int kNumStates>
struct Box {
  using Vector = Eigen::Matrix<double, kNumStates, 1>;
  Vector lower = -Vector::Ones();
  Vector upper = Vector::Ones();
};

namespace internal {
template <typename P, typename = void>
struct HasExactValue : std::false_type {};
template <typename P>
struct HasExactValue<P, std::void_t<decltype(std::declval<const P&>().ExactValue(
                            std::declval<const double*>(), std::declval<double*>()))>>
    : std::true_type {};
template <typename P, typename = void>
struct HasExactControl : std::false_type {};
template <typename P>
struct HasExactControl<P, std::void_t<decltype(std::declval<const P&>().ExactControl(
                              std::declval<const double*>(), std::declval<double*>()))>>
    : std::true_type {};
template <typename P, typename = void>
struct HasControlLimits : std::false_type {};
template <typename P>
struct HasControlLimits<P, std::void_t<decltype(std::declval<const P&>().control_limits)>>
    : std::true_type {};
}  // namespace internal

// The problem's control limits, or none when it has no control_limits member.
template <typename Problem>
ControlLimits<Problem::kNumControls> GetControlLimits(const Problem& problem) {
  if constexpr (internal::HasControlLimits<Problem>::value) {
    return problem.control_limits;
  } else {
    return ControlLimits<Problem::kNumControls>();
  }
}

template <typename Problem>
ControlLaw<Problem::kNumControls> MakeControlLaw(const Problem& problem) {
  return ControlLaw<Problem::kNumControls>(problem.control_weight, GetControlLimits(problem));
}

// V*(x) where the problem knows it; false otherwise.
template <typename Problem>
bool ExactValue(const Problem& problem, const double* x, double* v) {
  if constexpr (internal::HasExactValue<Problem>::value) {
    return problem.ExactValue(x, v);
  } else {
    return false;
  }
}

// u*(x) where the problem knows it; false otherwise.
template <typename Problem>
bool ExactControl(const Problem& problem, const double* x, double* u) {
  if constexpr (internal::HasExactControl<Problem>::value) {
    return problem.ExactControl(x, u);
  } else {
    return false;
  }
}

namespace internal {
// Checks of the parts that do not depend on the problem's type (problem.cc).
bool ValidateControlWeight(const Eigen::MatrixXd& r, std::string* error);
bool ValidateDomain(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                    std::string* error);
bool ValidateControlLimits(ControlLimitType type, const Eigen::VectorXd& lower,
                           const Eigen::VectorXd& upper, const Eigen::MatrixXd& r,
                           std::string* error);
}  // namespace internal

// Checks R (symmetric positive definite), the domain (finite, lower < upper, holds the origin),
// the limits (see control.h) and A(0) = 0. On failure returns false with a one-line reason.
template <typename Problem>
bool ValidateProblem(const Problem& problem, std::string* error) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  static_assert(n >= 1 && m >= 1, "a problem needs at least one state and one control");
  if (!internal::ValidateControlWeight(problem.control_weight, error)) return false;
  if (!internal::ValidateDomain(problem.domain.lower, problem.domain.upper, error)) return false;
  const ControlLimits<m> limits = GetControlLimits(problem);
  if (!internal::ValidateControlLimits(limits.type, limits.lower, limits.upper,
                                       problem.control_weight, error)) {
    return false;
  }
  double zero[n] = {};
  double a[n];
  problem.Drift(zero, a);
  for (int i = 0; i < n; ++i) {
    if (!(std::abs(a[i]) <= 1e-12)) {
      std::ostringstream out;
      out << "the origin is not an equilibrium: A(0)[" << i << "] = " << a[i];
      *error = out.str();
      return false;
    }
  }
  return true;
}

// The problem linearised at the origin: x' ~ a x + b u, r(x) ~ x^T q x, and r = R.
struct Linearization {
  Eigen::MatrixXd a;  // n x n, dA/dx(0), by Jets
  Eigen::MatrixXd b;  // n x m, B(0)
  Eigen::MatrixXd q;  // n x n, 1/2 d^2 r / dx^2 (0)
  Eigen::MatrixXd r;  // m x m
};

template <typename Problem>
Linearization Linearize(const Problem& problem) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  using Jet = ceres::Jet<double, n>;
  Linearization lin;
  lin.a.resize(n, n);
  lin.b.resize(n, m);
  lin.q.resize(n, n);
  lin.r = problem.control_weight;

  Jet x[n];
  Jet a[n];
  for (int i = 0; i < n; ++i) x[i] = Jet(0.0, i);
  problem.Drift(x, a);
  for (int i = 0; i < n; ++i) lin.a.row(i) = a[i].v.transpose();

  double zero[n] = {};
  double b[n * m];
  problem.InputMatrix(zero, b);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < m; ++k) lin.b(i, k) = b[i * m + k];
  }

  // The Hessian of r as central differences of its Jet gradient, Richardson-extrapolated over h
  // and h / 2: the O(h^2) term cancels, so it is exact up to rounding when r is a polynomial of
  // degree <= 5, O(h^4) otherwise. (A plain difference errs by ~h^2 times r's fourth derivatives,
  // which shows in V wherever the Hessian constraint pins V's quadratic part to the LQR value.)
  // Nested Jets would be exact but need every constant in the user's r to be written as T(...).
  auto difference = [&](double h) {
    Eigen::MatrixXd d(n, n);
    for (int c = 0; c < n; ++c) {
      Jet xp[n];
      Jet xm[n];
      for (int i = 0; i < n; ++i) {
        xp[i] = Jet(i == c ? h : 0.0, i);
        xm[i] = Jet(i == c ? -h : 0.0, i);
      }
      const Jet rp = problem.StateCost(xp);
      const Jet rm = problem.StateCost(xm);
      d.col(c) = 0.25 * (rp.v - rm.v) / h;
    }
    return d;
  };
  const double h = 1e-3;
  lin.q = (4.0 * difference(0.5 * h) - difference(h)) / 3.0;
  lin.q = 0.5 * (lin.q + lin.q.transpose()).eval();
  return lin;
}

// The LQR of the problem's linearisation at the origin.
template <typename Problem>
LqrResult SolveLqr(const Problem& problem) {
  const Linearization lin = Linearize(problem);
  return SolveLqr(lin.a, lin.b, lin.q, lin.r);
}

namespace internal {

// The steps that take an optional `const LqrResult* lqr` use the caller's when given (a run
// solves it once) and solve the problem's here otherwise.
template <typename Problem>
const LqrResult& GivenOrSolvedLqr(const Problem& problem, const LqrResult* given,
                                  LqrResult* storage) {
  if (given != nullptr) return *given;
  *storage = SolveLqr(problem);
  return *storage;
}

}  // namespace internal

}  // namespace xtfc

#endif  // XTFC_PROBLEM_H_
