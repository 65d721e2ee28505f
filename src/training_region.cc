#include "xtfc/training_region.h"

#include <sstream>

namespace xtfc {

bool TrainingRegionOptions::IsValid(std::string* error) const {
  std::ostringstream out;
  if (rounds < 1 || rounds > 10) {
    out << "region_rounds must be in [1, 10], got " << rounds;
  } else if (starts < 0 || starts > 100000) {
    out << "region_starts must be in [0, 100000], got " << starts;
  } else if (!(point_share > 0 && point_share <= 10)) {
    out << "region_point_share must be in (0, 10], got " << point_share;
  } else if (!(jitter >= 0 && jitter <= 1)) {
    out << "region_jitter must be in [0, 1], got " << jitter;
  } else if (!(max_growth > 1 && max_growth <= 100)) {
    out << "region_max_growth must be in (1, 100], got " << max_growth;
  } else if (!(lqr_run_gap >= 0 && lqr_run_gap <= 100)) {
    out << "region_lqr_run_gap must be in [0, 100], got " << lqr_run_gap;
  } else if (num_threads < 1 || num_threads > 1024) {
    out << "region_threads must be in [1, 1024], got " << num_threads;
  } else {
    return true;
  }
  *error = out.str();
  return false;
}

namespace internal {

int TubeStarts(const TrainingRegionOptions& options, int num_states) {
  if (options.starts > 0) return options.starts;
  // Every corner up to six states; above, 64 (of which BoundaryPoints draws half as corners),
  // so the runs grow with n, not 2^n.
  return (num_states <= 6 ? 1 << num_states : 64) + 16 * num_states;
}

PointMatrix JitterAround(const std::vector<double>& states, int num_states, int count,
                         const Eigen::VectorXd& width, double jitter, uint64_t seed) {
  const int available = static_cast<int>(states.size()) / num_states;
  PointMatrix points(count, num_states);
  std::mt19937_64 engine(seed);
  std::uniform_int_distribution<int> pick(0, available - 1);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int i = 0; i < count; ++i) {
    const int k = pick(engine);
    for (int c = 0; c < num_states; ++c) {
      points(i, c) = states[k * num_states + c] + jitter * width[c] * normal(engine);
    }
  }
  return points;
}

}  // namespace internal
}  // namespace xtfc
