// A trained controller as one dependency-free C99 source and header pair (math.h only), for a
// flight computer or a microcontroller without Ceres, Eigen or a JSON parser.
//
//   int xtfc_policy(const double x[n], double u[m], double* value);   (and xtfc_policyf, float)
//
// computes u(x) and, if value is not null, V(x), in one pass over the neurons with the constants
// of FoldedValue (folded_value.h), and returns 1 when x is outside the training box (or not
// finite; u and V are still computed) and 0 inside. The control law is folded in: with
// p = B(x)^T grad V, u = limit(L p), L = -1/2 R^-1 (no limit), diag(-1 / (2 R_kk)) (clip, then
// clamped to the box) or diag(-1 / (2 R_kk ubar_k)) (tanh limit, then ubar_k tanh). Where B is
// constant, L B^T is one m x n matrix; where it is not, the generated code calls a function the
// user supplies, <prefix>_input_matrix(x, b) (and <prefix>_input_matrixf), b n x m row-major, the
// problem's InputMatrix. The float variant stores and computes in float throughout.
//
//   xtfc::CExportOptions options;            // prefix "xtfc"
//   xtfc::CExport code;
//   if (!xtfc::ExportC(problem, model, lower, upper, options, &code, &error)) ...;
//   // write code.header to xtfc.h, code.source to xtfc.c

#ifndef XTFC_C_EXPORT_H_
#define XTFC_C_EXPORT_H_

#include <algorithm>
#include <cmath>
#include <string>

#include "Eigen/Core"
#include "xtfc/control.h"
#include "xtfc/folded_value.h"
#include "xtfc/problem.h"
#include "xtfc/sampling.h"
#include "xtfc/value_model.h"

namespace xtfc {

enum class InputMatrixExport {
  kAuto,      // constant if B is the same at the box's corners and 64 points inside, else hook
  kConstant,  // fold B in; an error if B is not constant on those points
  kHook,      // call <prefix>_input_matrix(x, b)
};

struct CExportOptions {
  // Prefix of every exported name (and of the files, by the tool): a C identifier.
  std::string prefix = "xtfc";
  InputMatrixExport input_matrix = InputMatrixExport::kAuto;
  // A line for the header's comment (e.g. where the model came from).
  std::string description;

  bool IsValid(std::string* error) const;
};

struct CExport {
  std::string header;
  std::string source;
  bool input_matrix_hook = false;  // the user must supply <prefix>_input_matrix[f]
};

// What the generator needs from a problem, without its types.
struct CExportSpec {
  int num_states = 0;
  int num_controls = 0;
  Eigen::VectorXd lower, upper;   // the training box
  ControlLimitType limit = ControlLimitType::kNone;
  Eigen::VectorXd limit_lower, limit_upper;
  Eigen::MatrixXd law;            // L, m x m
  Eigen::MatrixXd input_matrix;   // B (n x m) when constant; empty for the hook
};

// Writes the pair from a spec and a folded model (c_export.cc).
bool ExportC(const CExportSpec& spec, const FoldedValue& folded, const CExportOptions& options,
             CExport* out, std::string* error);

template <typename Problem>
bool ExportC(const Problem& problem, const ValueModel& model, const Eigen::VectorXd& lower,
             const Eigen::VectorXd& upper, const CExportOptions& options, CExport* out,
             std::string* error) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  if (!options.IsValid(error)) return false;
  if (model.is_spline()) {
    *error = "the C export writes the neurons' one-pass evaluation; a spline model has none yet";
    return false;
  }
  if (model.num_states() != n || lower.size() != n || upper.size() != n) {
    *error = "the model or training box does not have the problem's " + std::to_string(n) +
             " states";
    return false;
  }
  // The box's corners and spread points inside, where V and B are checked.
  const PointMatrix probes = SpreadPoints(lower, upper, (1 << std::min(n, 10)) + 64, 11);
  // A model whose V or gradient overflows in its box would export as C that returns inf or NaN.
  double vx[n];
  for (int p = 0; p < probes.rows(); ++p) {
    const double* x = probes.row(p).data();
    model.Gradient(x, vx);
    if (!std::isfinite(model.Value(x)) ||
        !std::all_of(vx, vx + n, [](double g) { return std::isfinite(g); })) {
      *error = "the model's V or its gradient is non-finite in its training box (at probe " +
               std::to_string(p + 1) + "): nothing to export";
      return false;
    }
  }
  CExportSpec spec;
  spec.num_states = n;
  spec.num_controls = m;
  spec.lower = lower;
  spec.upper = upper;
  const ControlLaw<m> law = MakeControlLaw(problem);
  spec.limit = law.limits().type;
  spec.limit_lower = law.limits().lower;
  spec.limit_upper = law.limits().upper;
  const Eigen::MatrixXd r = law.control_weight();
  switch (spec.limit) {
    case ControlLimitType::kNone:
      spec.law = -0.5 * r.inverse();
      break;
    case ControlLimitType::kClip:
      spec.law = (-0.5 / r.diagonal().array()).matrix().asDiagonal();
      break;
    case ControlLimitType::kTanh:
      spec.law = (-0.5 / (r.diagonal().array() * spec.limit_upper.array())).matrix().asDiagonal();
      break;
  }
  if (options.input_matrix != InputMatrixExport::kHook) {
    // B at the origin and the probes: equal everywhere or not constant.
    // Row-major like InputMatrix (a column vector when m = 1).
    Eigen::Matrix<double, n, m, m == 1 ? Eigen::ColMajor : Eigen::RowMajor> b0, b;
    double zero[n] = {};
    problem.InputMatrix(zero, b0.data());
    bool constant = b0.allFinite();
    for (int p = 0; constant && p < probes.rows(); ++p) {
      problem.InputMatrix(probes.row(p).data(), b.data());
      constant = (b.array() == b0.array()).all();
    }
    if (constant) {
      spec.input_matrix = b0;
    } else if (options.input_matrix == InputMatrixExport::kConstant) {
      *error = "input_matrix: B(x) is not constant over the training box; export it as a hook";
      return false;
    }
  }
  return ExportC(spec, FoldedValue(model), options, out, error);
}

}  // namespace xtfc

#endif  // XTFC_C_EXPORT_H_
