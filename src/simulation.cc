#include "xtfc/simulation.h"

#include <sstream>

namespace xtfc {

bool SimulationOptions::IsValid(std::string* error) const {
  std::ostringstream out;
  if (!(std::isfinite(horizon) && horizon > 0)) {
    out << "horizon: must be positive, got " << horizon;
  } else if (!(std::isfinite(output_step) && output_step > 0 && output_step <= horizon)) {
    out << "output_step: must be positive and at most the horizon, got " << output_step;
  } else if (horizon / output_step > 1e7) {
    out << "output_step: horizon / output_step is over 1e7 samples per trajectory";
  } else if (!(abs_tolerance > 0 && std::isfinite(abs_tolerance))) {
    out << "ode_abs_tolerance: must be positive, got " << abs_tolerance;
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
