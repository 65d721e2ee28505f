#include <cmath>
#include <sstream>

#include "Eigen/Cholesky"
#include "xtfc/problem.h"

namespace xtfc::internal {

bool ValidateControlWeight(const Eigen::MatrixXd& r, std::string* error) {
  std::ostringstream out;
  if (!r.allFinite()) {
    out << "control weight R has a non-finite entry";
  } else if ((r - r.transpose()).cwiseAbs().maxCoeff() > 1e-12 * std::max(1.0, r.cwiseAbs().maxCoeff())) {
    out << "control weight R is not symmetric";
  } else {
    Eigen::LLT<Eigen::MatrixXd> llt(r);
    // LLT succeeds on some semi-definite matrices in floating point: also ask for a pivot bounded
    // away from 0 relative to R's size.
    if (llt.info() != Eigen::Success ||
        llt.matrixL().toDenseMatrix().diagonal().minCoeff() <=
            1e-8 * std::sqrt(r.cwiseAbs().maxCoeff())) {
      out << "control weight R is not positive definite";
    } else {
      return true;
    }
  }
  *error = out.str();
  return false;
}

bool ValidateDomain(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                    std::string* error) {
  for (int i = 0; i < lower.size(); ++i) {
    std::ostringstream out;
    if (!std::isfinite(lower[i]) || !std::isfinite(upper[i])) {
      out << "domain bound " << i << " is not finite";
    } else if (!(lower[i] < upper[i])) {
      out << "domain lower bound " << lower[i] << " is not below upper bound " << upper[i]
          << " in state " << i;
    } else if (lower[i] > 0 || upper[i] < 0) {
      out << "domain [" << lower[i] << ", " << upper[i] << "] of state " << i
          << " does not contain the origin, where V(0) = 0 is imposed";
    } else {
      continue;
    }
    *error = out.str();
    return false;
  }
  return true;
}

bool ValidateControlLimits(ControlLimitType type, const Eigen::VectorXd& lower,
                           const Eigen::VectorXd& upper, const Eigen::MatrixXd& r,
                           std::string* error) {
  if (type == ControlLimitType::kNone) return true;
  const Eigen::MatrixXd off_diagonal = r - Eigen::MatrixXd(r.diagonal().asDiagonal());
  if (off_diagonal.cwiseAbs().maxCoeff() > 0) {
    *error =
        "control limits need a diagonal control weight R (the box-constrained minimiser is a "
        "clamp only then)";
    return false;
  }
  for (int k = 0; k < lower.size(); ++k) {
    std::ostringstream out;
    if (std::isnan(lower[k]) || std::isnan(upper[k])) {
      out << "control limit of control " << k << " is NaN";
    } else if (!(lower[k] < upper[k])) {
      out << "control lower limit " << lower[k] << " is not below upper limit " << upper[k]
          << " for control " << k;
    } else if (lower[k] > 0 || upper[k] < 0) {
      out << "control limits [" << lower[k] << ", " << upper[k] << "] of control " << k
          << " exclude u = 0, so the origin cannot be an equilibrium";
    } else if (type == ControlLimitType::kTanh &&
               (!std::isfinite(upper[k]) || lower[k] != -upper[k])) {
      out << "tanh control limits must be finite and symmetric, got [" << lower[k] << ", "
          << upper[k] << "] for control " << k;
    } else {
      continue;
    }
    *error = out.str();
    return false;
  }
  return true;
}

}  // namespace xtfc::internal
