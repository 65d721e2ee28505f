#include "xtfc/simulation.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "boost/numeric/odeint.hpp"

namespace xtfc {

bool SimulationOptions::IsValid(std::string* error) const {
  std::ostringstream out;
  if (!(std::isfinite(horizon) && horizon > 0)) {
    out << "horizon: must be positive, got " << horizon;
  } else if (!(std::isfinite(output_step) && output_step > 0 && output_step <= horizon)) {
    out << "output_step: must be positive and at most the horizon, got " << output_step;
  } else if (horizon / output_step > 1e7) {
    out << "output_step: horizon / output_step is over 1e7 samples per trajectory";
  } else if (!(abs_tolerance >= 1e-15 && abs_tolerance <= 1)) {
    // Near the origin the absolute tolerance is the one that binds: far below double precision
    // of the states the steps collapse and the run ends at max_steps, far above it the
    // integration is not one.
    out << "ode_abs_tolerance: must be in [1e-15, 1], got " << abs_tolerance;
  } else if (!(rel_tolerance >= 1e-15 && rel_tolerance <= 1)) {
    // Below double precision no step meets it, and the run ends only at max_steps.
    out << "ode_rel_tolerance: must be in [1e-15, 1], got " << rel_tolerance;
  } else if (!(convergence_tolerance > 0 && std::isfinite(convergence_tolerance))) {
    out << "convergence_tolerance: must be positive, got " << convergence_tolerance;
  } else if (max_steps < 1) {
    out << "max_steps: must be positive, got " << max_steps;
  } else {
    return true;
  }
  *error = out.str();
  return false;
}

namespace internal {

Trajectory IntegrateAdaptive(int n, int m, const ClosedLoopRate& rate, const Controller& controller,
                             const double* x0, const SimulationOptions& options) {
  namespace odeint = boost::numeric::odeint;
  using State = std::vector<double>;
  auto dynamics = [&rate](const State& s, State& dsdt, double /*t*/) { rate(s.data(), dsdt.data()); };

  Trajectory trajectory;
  std::vector<double> u(m);
  auto observe = [&](const State& s, double t) {
    controller(s.data(), u.data());
    trajectory.t.push_back(t);
    trajectory.x.insert(trajectory.x.end(), s.begin(), s.begin() + n);
    trajectory.u.insert(trajectory.u.end(), u.begin(), u.end());
    trajectory.cost.push_back(s[n]);
    for (double v : s) trajectory.finite = trajectory.finite && std::isfinite(v);
  };

  State s(n + 1, 0.0);
  std::copy(x0, x0 + n, s.begin());
  auto stepper = odeint::make_dense_output(options.abs_tolerance, options.rel_tolerance,
                                           odeint::runge_kutta_dopri5<State>());
  // Sampled on the output grid from the dense output; a non-finite state ends the run, since the
  // adaptive stepper would otherwise shrink its step for ever.
  const int steps = static_cast<int>(std::llround(options.horizon / options.output_step));
  observe(s, 0.0);
  stepper.initialize(s, 0.0, options.output_step);
  int taken = 0;
  State sample(n + 1);
  const auto finite = [](const State& state) {
    return std::all_of(state.begin(), state.end(), [](double v) { return std::isfinite(v); });
  };
  for (int k = 1; k <= steps && trajectory.finite; ++k) {
    const double t = k * options.output_step;
    while (stepper.current_time() < t && taken < options.max_steps) {
      stepper.do_step(dynamics);
      ++taken;
      // A trial step so long that the state overflows has a NaN error estimate, which the
      // controller accepts: retry it shorter from where it began. A state that overflows over
      // any step is the closed loop's, and ends the run at the next sample.
      const double from = stepper.previous_time();
      const double dt = stepper.current_time() - from;
      if (!finite(stepper.current_state()) && finite(stepper.previous_state()) &&
          dt > 1e-12 * options.horizon) {
        const State before = stepper.previous_state();  // initialize overwrites it
        stepper.initialize(before, from, dt / 16);
      }
    }
    if (stepper.current_time() < t) {
      // Ended by the step cap: the last sample is where it stopped, so that its cost counts.
      if (stepper.current_time() > trajectory.t.back()) {
        observe(stepper.current_state(), stepper.current_time());
      }
      trajectory.completed = false;
      break;
    }
    stepper.calc_state(t, sample);
    observe(sample, t);
  }
  trajectory.completed = trajectory.completed && trajectory.finite;
  return trajectory;
}

Trajectory IntegrateOnMesh(int n, int m, const ClosedLoopRate& rate, const Controller& controller,
                           const double* x0, const std::vector<double>& t, int substeps,
                           double bound) {
  namespace odeint = boost::numeric::odeint;
  using State = std::vector<double>;
  auto dynamics = [&rate](const State& s, State& dsdt, double /*t*/) { rate(s.data(), dsdt.data()); };
  Trajectory trajectory;
  State s(n + 1, 0.0);
  std::copy(x0, x0 + n, s.begin());
  std::vector<double> u(m);
  auto observe = [&](double time) {
    controller(s.data(), u.data());
    trajectory.t.push_back(time);
    trajectory.x.insert(trajectory.x.end(), s.begin(), s.begin() + n);
    trajectory.u.insert(trajectory.u.end(), u.begin(), u.end());
    trajectory.cost.push_back(s[n]);
  };
  odeint::runge_kutta4<State> stepper;
  if (t.empty()) return trajectory;
  observe(t[0]);
  for (size_t k = 0; k + 1 < t.size(); ++k) {
    const double h = (t[k + 1] - t[k]) / substeps;
    for (int j = 0; j < substeps; ++j) stepper.do_step(dynamics, s, t[k] + j * h, h);
    bool inside = true;
    for (int i = 0; i <= n; ++i) trajectory.finite = trajectory.finite && std::isfinite(s[i]);
    for (int i = 0; i < n; ++i) inside = inside && std::abs(s[i]) <= bound;
    if (!trajectory.finite || !inside) {
      trajectory.completed = false;
      return trajectory;
    }
    observe(t[k + 1]);
  }
  return trajectory;
}

double Norm(const double* x, int n) {
  double s = 0;
  for (int i = 0; i < n; ++i) s += x[i] * x[i];
  return std::sqrt(s);
}

double Median(std::vector<double> values) {
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  if (values.size() % 2 == 1) return values[mid];
  const double upper = values[mid];
  return 0.5 * (upper + *std::max_element(values.begin(), values.begin() + mid));
}

}  // namespace internal
}  // namespace xtfc
