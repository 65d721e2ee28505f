#include "xtfc/verification.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>

#include "Eigen/SVD"

#include "xtfc/solver.h"
#include "xtfc/simulation.h"

namespace xtfc {
namespace {

// The refit's dense starts x features matrix, at most (it is copied by the SVD): 400 MB.
constexpr double kMaxRefitEntries = 5e7;

// The largest of x, NaN if x is empty: a NaN (a diverged closed loop, a V that overflowed) makes
// the maximum NaN rather than vanish.
double MaxOrNaN(const std::vector<double>& x) {
  double m = x.empty() ? kNaN : -std::numeric_limits<double>::infinity();
  for (double v : x) m = std::isnan(v) || std::isnan(m) ? kNaN : std::max(m, v);
  return m;
}

}  // namespace

bool VerificationOptions::IsValid(std::string* error) const {
  if (!optimizer.IsValid(error)) return false;
  std::ostringstream out;
  if (substeps < 2 || substeps > 1024) {
    out << "substeps must be in [2, 1024], got " << substeps;
  } else if (!(convergence_ratio > 0 && convergence_ratio < 1)) {
    out << "convergence_ratio must be in (0, 1), got " << convergence_ratio;
  } else if (num_threads < 1 || num_threads > 1024) {
    out << "num_threads must be in [1, 1024], got " << num_threads;
  } else if (neighbours < 0 || neighbours > 100) {
    out << "neighbours must be in [0, 100], got " << neighbours;
  } else if (continuation_passes < 1 || continuation_passes > 100) {
    out << "continuation_passes must be in [1, 100], got " << continuation_passes;
  } else {
    return true;
  }
  *error = out.str();
  return false;
}

bool BasisFitOptions::IsValid(std::string* error) const {
  if (holdout_every < 2 || holdout_every > 1000000) {
    *error = "holdout_every must be in [2, 1000000], got " + std::to_string(holdout_every);
    return false;
  }
  for (int size : sizes) {
    if (size < 1 || size > kMaxBasisSize) {
      *error = "sizes must be in [1, " + std::to_string(kMaxBasisSize) + "], got " +
               std::to_string(size);
      return false;
    }
  }
  if (!sizes.empty()) {
    const bool box = lower.size() > 0 && lower.size() == upper.size() && lower.allFinite() &&
                     upper.allFinite() && (lower.array() < upper.array()).all();
    if (!box) {
      *error = "sizes: lower and upper must be the model's domain, lower < upper";
      return false;
    }
  }
  return true;
}

namespace {

using StartList = std::vector<const StartVerification*>;

// Median and max of |V - J_opt| / J_opt over starts.
void RelativeErrors(const ValueModel& m, const StartList& starts, double* median, double* max) {
  std::vector<double> e;
  for (const StartVerification* v : starts) {
    e.push_back(std::abs(m.Value(v->x0.data()) - v->j_opt) / v->j_opt);
  }
  *median = internal::Median(e);
  *max = MaxOrNaN(e);
}

// basis' beta refitted to J_opt at the fitted starts (ridge, damping by leave-one-out), judged
// on both sets.
BasisRefit Refit(const ValueModel& basis, const StartList& fitted, const StartList& held_out) {
  BasisRefit out;
  const int n = basis.num_states();
  const int num_hidden = basis.num_hidden();
  const int rows = static_cast<int>(fitted.size());
  out.num_hidden = num_hidden;
  // The fit is dense in the basis: a spline's coefficients can number millions.
  if (static_cast<double>(rows) * num_hidden > kMaxRefitEntries) {
    std::ostringstream why;
    why << "a dense refit of " << num_hidden << " features at " << rows
        << " starts is too large (at most " << kMaxRefitEntries << " entries)";
    out.message = why.str();
    return out;
  }
  // Rows scaled by 1 / J_opt fit the relative errors verification reports; columns scaled to
  // unit norm so that the damping means the same for every model.
  Eigen::MatrixXd a(rows, num_hidden);
  Eigen::VectorXd y(rows);
  Eigen::VectorXd phi(num_hidden);
  for (int k = 0; k < rows; ++k) {
    const StartVerification& v = *fitted[k];
    CHECK_EQ(v.x0.size(), n);
    basis.Features(v.x0.data(), phi.data());
    a.row(k) = phi.transpose() / v.j_opt;
    y[k] = (v.j_opt - v.x0.dot(basis.quadratic() * v.x0)) / v.j_opt;
  }
  Eigen::VectorXd scale = a.colwise().norm().transpose();
  for (int j = 0; j < num_hidden; ++j) {
    if (!(scale[j] > 0)) scale[j] = 1.0;
  }
  a *= scale.cwiseInverse().asDiagonal();
  // Ridge by SVD: for damping d, beta = V diag(s / (s^2 + d)) U^T y, and the leave-one-out
  // residuals are (y - yhat)_i / (1 - h_ii) with h_ii = sum_k U_ik^2 s_k^2 / (s_k^2 + d), so
  // every candidate d costs one pass over U. The candidates reach far below eps: fits whose
  // weights cancel (the clipped pendulum's) need the small singular values, which BDCSVD
  // resolves to eps times the largest.
  const Eigen::BDCSVD<Eigen::MatrixXd> svd(a, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const Eigen::VectorXd& s = svd.singularValues();
  const Eigen::MatrixXd& u = svd.matrixU();
  if (!(s.size() > 0 && s[0] > 0) || !u.allFinite()) {
    out.message = "the features vanish at the fitted starts";
    return out;
  }
  const Eigen::VectorXd uty = u.transpose() * y;
  const Eigen::MatrixXd u2 = u.cwiseAbs2();
  const double s2max = s[0] * s[0];
  double best_press = std::numeric_limits<double>::infinity();
  for (int e = -28; e <= 0; ++e) {
    const double d = std::pow(10.0, e) * s2max;
    const Eigen::VectorXd shrink =
        s.cwiseAbs2().cwiseQuotient((s.cwiseAbs2().array() + d).matrix());
    const Eigen::VectorXd fitted_values = u * shrink.cwiseProduct(uty);
    const Eigen::VectorXd leverage = u2 * shrink;
    const double press =
        ((y - fitted_values).array() / (1.0 - leverage.array()).max(1e-12)).square().sum();
    if (press < best_press) {
      best_press = press;
      out.damping = std::pow(10.0, e);
    }
  }
  const double d = out.damping * s2max;
  const Eigen::VectorXd coefficients =
      svd.matrixV() *
      s.cwiseQuotient((s.cwiseAbs2().array() + d).matrix()).cwiseProduct(uty);
  ValueModel refit = basis;
  *refit.mutable_beta() = coefficients.cwiseQuotient(scale);
  if (!refit.beta().allFinite()) {
    out.message = "the refitted weights are not finite";
    return out;
  }
  RelativeErrors(refit, fitted, &out.fitted_median, &out.fitted_max);
  RelativeErrors(refit, held_out, &out.held_out_median, &out.held_out_max);
  out.success = true;
  return out;
}

}  // namespace

BasisFitReport FitBasisToOptimum(const ValueModel& model, const VerificationReport& report,
                                 const BasisFitOptions& options) {
  BasisFitReport out;
  if (!options.IsValid(&out.message)) return out;
  if (!options.sizes.empty() && options.lower.size() != model.num_states()) {
    out.message = "sizes: the domain has " + std::to_string(options.lower.size()) +
                  " states, the model " + std::to_string(model.num_states());
    return out;
  }
  StartList usable, fitted, held_out;
  for (const StartVerification& v : report.starts) {
    // x0 = 0 is exact by construction and has no relative error (as in the summary).
    if (v.optimizer_success && v.optimizer_converged && v.j_opt > 0) usable.push_back(&v);
  }
  // Every holdout_every-th of a seeded permutation, in start order within each set. The swaps
  // use the engine's output alone, which the standard fixes (its distributions it does not).
  std::vector<int> order(usable.size());
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 random(options.seed);
  for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[random() % i]);
  std::vector<bool> held(usable.size(), false);
  for (size_t r = 0; r < order.size(); ++r) {
    held[order[r]] = r % options.holdout_every == static_cast<size_t>(options.holdout_every - 1);
  }
  for (size_t k = 0; k < usable.size(); ++k) (held[k] ? held_out : fitted).push_back(usable[k]);
  out.fitted = static_cast<int>(fitted.size());
  out.held_out = static_cast<int>(held_out.size());
  if (held_out.empty() || out.fitted < 2) {
    out.message = "the basis fit needs at least " + std::to_string(options.holdout_every) +
                  " verified starts (every " + std::to_string(options.holdout_every) +
                  "th is held out), got " + std::to_string(out.fitted + out.held_out);
    return out;
  }
  out.refit = Refit(model, fitted, held_out);
  if (!out.refit.success) {
    out.message = "the basis fit: " + out.refit.message;
    return out;
  }
  RelativeErrors(model, held_out, &out.model_median, &out.model_max);
  const Eigen::VectorXd input_scale = internal::InputScale(options.lower, options.upper);
  for (int size : options.sizes) {
    ValueModelOptions drawn = model.options();
    // Fresh bases are neurons, whatever the model's own.
    drawn.basis = Basis::kNeurons;
    drawn.num_hidden = size;
    drawn.seed = DeriveSeed(options.seed, 1000 + static_cast<uint64_t>(size));
    ValueModel fresh(drawn, input_scale);
    fresh.set_quadratic(model.quadratic());
    out.sizes.push_back(Refit(fresh, fitted, held_out));
  }
  out.success = true;
  return out;
}

namespace internal {

VerificationSummary Summarize(const std::vector<StartVerification>& starts) {
  VerificationSummary s;
  s.starts = static_cast<int>(starts.size());
  std::vector<double> value, learned, lqr;
  double max_error = 0;
  for (size_t k = 0; k < starts.size(); ++k) {
    const StartVerification& v = starts[k];
    if (!v.optimizer_success || !v.optimizer_converged) {
      ++s.optimizer_failures;
      continue;
    }
    ++s.verified;
    s.reoptimized += v.reoptimized;
    s.continued += v.continued;
    s.two_optima += !std::isnan(v.other_optimum);
    // x0 = 0 has J_opt = 0 and no relative error; it is right by construction (V(0) = 0).
    if (!(v.j_opt > 0)) continue;
    max_error = std::max(max_error, v.j_opt_error / v.j_opt);
    // A NaN error (a V that overflowed) is the worst, as it makes the maximum NaN.
    const double worst = s.worst_value_start < 0 ? 0 : starts[s.worst_value_start].value_error;
    if (s.worst_value_start < 0 || (!std::isnan(worst) && !(v.value_error <= worst))) {
      s.worst_value_start = static_cast<int>(k);
    }
    value.push_back(v.value_error);
    learned.push_back(v.learned_gap);
    lqr.push_back(v.lqr_gap);
    if (v.learned_converged && std::isfinite(v.j_learned) && std::isfinite(v.j_lqr) &&
        v.j_lqr > 0) {
      const double excess = (v.j_learned - v.j_lqr) / v.j_lqr;
      if (s.worst_excess_start < 0 || excess > s.max_excess_over_lqr) {
        s.max_excess_over_lqr = excess;
        s.worst_excess_start = static_cast<int>(k);
      }
    }
    s.learned_not_converged += !v.learned_converged;
    // A learned loop that did not converge has a meaningless cost; it counts as worse.
    s.learned_worse_than_lqr += !v.learned_converged || !std::isfinite(v.j_learned) ||
                                v.j_learned > v.j_lqr * (1 + kCostTieTolerance);
  }
  s.median_value_error = Median(value);
  s.max_value_error = MaxOrNaN(value);
  s.median_learned_gap = Median(learned);
  s.max_learned_gap = MaxOrNaN(learned);
  s.median_lqr_gap = Median(lqr);
  s.max_lqr_gap = MaxOrNaN(lqr);
  s.max_j_opt_error = s.verified > 0 ? max_error : kNaN;
  return s;
}

KeptOptimum Keep(const TrajectoryOptimum& opt, int n, int m) {
  KeptOptimum kept;
  kept.first_mesh_cost = opt.first_mesh_cost;
  TrajectoryGuess& guess = kept.trajectory;
  const int nodes = static_cast<int>(opt.t.size());
  if (nodes < 2) return kept;
  const int stride = (nodes - 1 + kGuessIntervals - 1) / kGuessIntervals;
  for (int k = 0;; k = std::min(k + stride, nodes - 1)) {
    guess.t.push_back(opt.t[k]);
    guess.x.insert(guess.x.end(), opt.x.begin() + k * n, opt.x.begin() + (k + 1) * n);
    guess.u.insert(guess.u.end(), opt.u.begin() + k * m, opt.u.begin() + (k + 1) * m);
    if (k == nodes - 1) break;
  }
  return kept;
}

std::vector<std::vector<int>> NearestStarts(const PointMatrix& starts, int k) {
  const int count = static_cast<int>(starts.rows());
  Eigen::RowVectorXd scale = starts.colwise().maxCoeff() - starts.colwise().minCoeff();
  for (int i = 0; i < scale.size(); ++i) scale[i] = scale[i] > 0 ? 1 / scale[i] : 1.0;
  const int kept = std::min(k, count - 1);
  std::vector<std::vector<int>> near(count);
  std::vector<std::pair<double, int>> d(count);
  for (int s = 0; s < count; ++s) {
    for (int r = 0; r < count; ++r) {
      d[r] = {r == s ? std::numeric_limits<double>::infinity()
                     : (starts.row(r) - starts.row(s)).cwiseProduct(scale).squaredNorm(),
              r};
    }
    std::partial_sort(d.begin(), d.begin() + kept, d.end());
    for (int j = 0; j < kept; ++j) near[s].push_back(d[j].second);
  }
  return near;
}

}  // namespace internal
}  // namespace xtfc
