#include "xtfc/rollout_costs.h"

#include <sstream>

namespace xtfc {

bool RolloutOptions::IsValid(std::string* error) const {
  std::ostringstream out;
  if (starts < 0 || starts > 100000) {
    out << "rollout_starts must be in [0, 100000], got " << starts;
  } else if (rounds < 1 || rounds > 10) {
    out << "rollout_rounds must be in [1, 10], got " << rounds;
  } else if (!(weight > 0 && weight <= 1e6)) {
    out << "rollout_weight must be in (0, 1e6], got " << weight;
  } else if (per_trajectory < 1 || per_trajectory > 1000) {
    out << "rollout_per_trajectory must be in [1, 1000], got " << per_trajectory;
  } else if (intervals < 10 || intervals > 1000000) {
    out << "rollout_intervals must be in [10, 1e6], got " << intervals;
  } else if (num_threads < 1) {
    out << "rollout_threads must be positive, got " << num_threads;
  } else if (!(tolerance >= 0 && tolerance < 1)) {
    out << "rollout_tolerance must be in [0, 1), got " << tolerance;
  } else {
    return true;
  }
  *error = out.str();
  return false;
}

}  // namespace xtfc
