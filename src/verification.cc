#include "xtfc/verification.h"

#include <sstream>

#include "xtfc/simulation.h"

namespace xtfc {

bool VerificationOptions::IsValid(std::string* error) const {
  if (!optimizer.IsValid(error)) return false;
  std::ostringstream out;
  if (substeps < 2 || substeps > 1024) {
    out << "substeps must be in [2, 1024], got " << substeps;
  } else if (!(convergence_ratio > 0 && convergence_ratio < 1)) {
    out << "convergence_ratio must be in (0, 1), got " << convergence_ratio;
  } else if (num_threads < 1 || num_threads > 1024) {
    out << "num_threads must be in [1, 1024], got " << num_threads;
  } else {
    return true;
  }
  *error = out.str();
  return false;
}

namespace internal {

VerificationSummary Summarize(const std::vector<StartVerification>& starts) {
  VerificationSummary s;
  s.starts = static_cast<int>(starts.size());
  std::vector<double> value, learned, lqr;
  double max_error = 0;
  for (const StartVerification& v : starts) {
    if (!v.optimizer_success || !v.optimizer_converged) {
      ++s.optimizer_failures;
      continue;
    }
    ++s.verified;
    s.reoptimized += v.reoptimized;
    // x0 = 0 has J_opt = 0 and no relative error; it is right by construction (V(0) = 0).
    if (!(v.j_opt > 0)) continue;
    max_error = std::max(max_error, v.j_opt_error / v.j_opt);
    value.push_back(v.value_error);
    learned.push_back(v.learned_gap);
    lqr.push_back(v.lqr_gap);
    s.learned_not_converged += !v.learned_converged;
    // A learned loop that did not converge has a meaningless cost; it counts as worse.
    s.learned_worse_than_lqr += !v.learned_converged || !std::isfinite(v.j_learned) ||
                                v.j_learned > v.j_lqr * (1 + kCostTieTolerance);
  }
  auto max_of = [](const std::vector<double>& x) {
    double m = x.empty() ? kNaN : -std::numeric_limits<double>::infinity();
    // A NaN (a diverged closed loop) makes the maximum NaN rather than vanish.
    for (double v : x) m = std::isnan(v) || std::isnan(m) ? kNaN : std::max(m, v);
    return m;
  };
  s.median_value_error = Median(value);
  s.max_value_error = max_of(value);
  s.median_learned_gap = Median(learned);
  s.max_learned_gap = max_of(learned);
  s.median_lqr_gap = Median(lqr);
  s.max_lqr_gap = max_of(lqr);
  s.max_j_opt_error = s.verified > 0 ? max_error : kNaN;
  return s;
}

}  // namespace internal
}  // namespace xtfc
