#include "xtfc/c_export.h"

#include <cctype>
#include <cmath>
#include <cstdio>
#include <sstream>

namespace xtfc {
namespace {

// One scalar type of the generated code.
struct Scalar {
  const char* type;    // "double" or "float"
  const char* suffix;  // of functions and arrays: "" or "f"
  bool is_float;
};

// A literal that reads back to the same double (17 digits) or float (9 digits); always with an
// exponent, so "1" cannot become the invalid float literal "1f".
std::string Literal(double value, const Scalar& s) {
  if (std::isinf(value)) {
    return std::string(value < 0 ? "-" : "") + (s.is_float ? "HUGE_VALF" : "HUGE_VAL");
  }
  char buffer[40];
  if (s.is_float) {
    std::snprintf(buffer, sizeof(buffer), "%.8ef", static_cast<double>(static_cast<float>(value)));
  } else {
    std::snprintf(buffer, sizeof(buffer), "%.16e", value);
  }
  return buffer;
}

// static const T name[rows][cols] (or [rows] when cols is 0), row-major.
void Array(std::ostream& out, const std::string& name, const Eigen::MatrixXd& values, bool matrix,
           const Scalar& s) {
  out << "static const " << s.type << " " << name << s.suffix << "[" << values.rows() << "]";
  if (matrix) out << "[" << values.cols() << "]";
  out << " = {";
  for (int r = 0; r < values.rows(); ++r) {
    if (matrix) out << (r == 0 ? "\n  {" : ",\n  {");
    else if (r % 4 == 0) out << "\n  ";
    for (int c = 0; c < values.cols(); ++c) {
      if (c > 0) out << ", ";
      out << Literal(values(r, c), s);
    }
    if (matrix) out << "}";
    else if (r + 1 < values.rows()) out << ", ";
  }
  out << "\n};\n";
}

void Function(std::ostream& out, const CExportSpec& spec, const FoldedValue& f,
              const std::string& prefix, const Scalar& s) {
  const int n = spec.num_states, m = spec.num_controls;
  const std::string t = s.type, x = s.suffix;
  const std::string exp_fn = s.is_float ? "expf" : "exp";
  const std::string tanh_fn = s.is_float ? "tanhf" : "tanh";
  const std::string one = s.is_float ? "1.0f" : "1.0";
  const std::string two = s.is_float ? "2.0f" : "2.0";
  out << "\nint " << prefix << "_policy" << x << "(const " << t << " x[" << n << "], " << t
      << " u[" << m << "], " << t << "* value) {\n"
      << "  " << t << " g[" << n << "];\n"
      << "  " << t << " v = -offset" << x << ";\n"
      << "  int i, j, k, outside = 0;\n"
      << "  for (i = 0; i < " << n << "; ++i) {\n"
      << "    " << t << " qx = 0;\n"
      << "    for (k = 0; k < " << n << "; ++k) qx += quadratic" << x << "[i][k] * x[k];\n"
      << "    v += x[i] * (qx - linear" << x << "[i]);\n"
      << "    g[i] = " << two << " * qx - linear" << x << "[i];\n"
      << "    /* Written so that NaN counts as outside. */\n"
      << "    if (!(x[i] >= box_lower" << x << "[i] && x[i] <= box_upper" << x << "[i])) outside = 1;\n"
      << "  }\n"
      << "  for (j = 0; j < " << f.num_hidden() << "; ++j) {\n"
      << "    " << t << " z = bias" << x << "[j], d;\n"
      << "    for (i = 0; i < " << n << "; ++i) z += weight" << x << "[j][i] * x[i];\n";
  if (f.activation() == Activation::kTanh) {
    out << "    {\n"
        << "      const " << t << " th = " << tanh_fn << "(slope" << x << " * z);\n"
        << "      v += beta" << x << "[j] * th;\n"
        << "      d = beta" << x << "[j] * slope" << x << " * (" << one << " - th * th);\n"
        << "    }\n";
  } else {
    out << "    {\n"
        << "      const " << t << " sg = " << one << " / (" << one << " + " << exp_fn << "(-slope"
        << x << " * z));\n"
        << "      v += beta" << x << "[j] * z * sg;\n"
        << "      d = beta" << x << "[j] * sg * (" << one << " + slope" << x << " * z * (" << one
        << " - sg));\n"
        << "    }\n";
  }
  out << "    for (i = 0; i < " << n << "; ++i) g[i] += d * weight" << x << "[j][i];\n"
      << "  }\n";
  const bool hook = spec.input_matrix.size() == 0;
  if (hook) {
    out << "  {\n"
        << "    " << t << " b[" << n * m << "], p[" << m << "];\n"
        << "    " << prefix << "_input_matrix" << x << "(x, b);\n"
        << "    for (k = 0; k < " << m << "; ++k) {\n"
        << "      p[k] = 0;\n"
        << "      for (i = 0; i < " << n << "; ++i) p[k] += b[i * " << m << " + k] * g[i];\n"
        << "    }\n"
        << "    for (k = 0; k < " << m << "; ++k) {\n"
        << "      u[k] = 0;\n"
        << "      for (i = 0; i < " << m << "; ++i) u[k] += law" << x << "[k][i] * p[i];\n"
        << "    }\n"
        << "  }\n";
  } else {
    out << "  for (k = 0; k < " << m << "; ++k) {\n"
        << "    u[k] = 0;\n"
        << "    for (i = 0; i < " << n << "; ++i) u[k] += gain" << x << "[k][i] * g[i];\n"
        << "  }\n";
  }
  if (spec.limit == ControlLimitType::kClip) {
    out << "  for (k = 0; k < " << m << "; ++k) {\n"
        << "    if (u[k] < u_lower" << x << "[k]) u[k] = u_lower" << x << "[k];\n"
        << "    if (u[k] > u_upper" << x << "[k]) u[k] = u_upper" << x << "[k];\n"
        << "  }\n";
  } else if (spec.limit == ControlLimitType::kTanh) {
    out << "  for (k = 0; k < " << m << "; ++k) u[k] = u_upper" << x << "[k] * " << tanh_fn
        << "(u[k]);\n";
  }
  out << "  if (value) *value = v;\n"
      << "  return outside;\n"
      << "}\n";
}

void Constants(std::ostream& out, const CExportSpec& spec, const FoldedValue& f,
               const Scalar& s) {
  out << "\n/* " << s.type << " */\n";
  out << "static const " << s.type << " slope" << s.suffix << " = " << Literal(f.slope(), s)
      << ";\n";
  out << "static const " << s.type << " offset" << s.suffix << " = " << Literal(f.offset(), s)
      << ";\n";
  Array(out, "box_lower", spec.lower, false, s);
  Array(out, "box_upper", spec.upper, false, s);
  Array(out, "quadratic", f.quadratic(), true, s);
  Array(out, "linear", f.linear(), false, s);
  Array(out, "bias", f.biases(), false, s);
  Array(out, "beta", f.beta(), false, s);
  Array(out, "weight", f.weights(), true, s);
  if (spec.input_matrix.size() == 0) {
    Array(out, "law", spec.law, true, s);
  } else {
    Array(out, "gain", spec.law * spec.input_matrix.transpose(), true, s);
  }
  if (spec.limit == ControlLimitType::kClip) Array(out, "u_lower", spec.limit_lower, false, s);
  if (spec.limit != ControlLimitType::kNone) Array(out, "u_upper", spec.limit_upper, false, s);
}

bool IsIdentifier(const std::string& s) {
  if (s.empty() || s.size() > 60 || std::isdigit(static_cast<unsigned char>(s[0]))) return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_')) return false;
  }
  return true;
}

}  // namespace

bool CExportOptions::IsValid(std::string* error) const {
  if (!IsIdentifier(prefix)) {
    *error = "prefix: must be a C identifier (letters, digits and _, not starting with a digit, "
             "at most 60 characters), got '" + prefix + "'";
    return false;
  }
  if (description.find("*/") != std::string::npos ||
      description.find('\n') != std::string::npos) {
    *error = "description: must be one line without '*/'";
    return false;
  }
  return true;
}

bool ExportC(const CExportSpec& spec, const FoldedValue& folded, const CExportOptions& options,
             CExport* out, std::string* error) {
  if (!options.IsValid(error)) return false;
  const int n = spec.num_states, m = spec.num_controls;
  if (folded.num_states() != n || spec.lower.size() != n || spec.upper.size() != n ||
      spec.law.rows() != m || spec.law.cols() != m ||
      (spec.input_matrix.size() != 0 &&
       (spec.input_matrix.rows() != n || spec.input_matrix.cols() != m))) {
    *error = "the model, training box, control law and input matrix disagree in size";
    return false;
  }
  const bool finite = folded.weights().allFinite() && folded.biases().allFinite() &&
                      folded.beta().allFinite() && folded.quadratic().allFinite() &&
                      folded.linear().allFinite() && std::isfinite(folded.offset()) &&
                      spec.lower.allFinite() && spec.upper.allFinite() && spec.law.allFinite() &&
                      spec.input_matrix.allFinite();
  if (!finite) {
    *error = "the model has non-finite numbers";
    return false;
  }
  const std::string& p = options.prefix;
  std::string guard = p + "_H_";
  for (char& c : guard) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  out->input_matrix_hook = spec.input_matrix.size() == 0;
  const Scalar dbl{"double", "", false}, flt{"float", "f", true};

  std::ostringstream h;
  h << "/* Generated by xtfc_export: a learned optimal feedback controller";
  if (!options.description.empty()) h << ",\n * " << options.description;
  h << ".\n * " << n << " states, " << m << " controls, " << folded.num_hidden()
    << " neurons; C99, depends on math.h only (link with -lm). */\n"
    << "#ifndef " << guard << "\n#define " << guard << "\n\n"
    << "#define " << guard.substr(0, guard.size() - 3) << "_NUM_STATES " << n << "\n"
    << "#define " << guard.substr(0, guard.size() - 3) << "_NUM_CONTROLS " << m << "\n\n"
    << "#ifdef __cplusplus\nextern \"C\" {\n#endif\n\n"
    << "/* u(x) into u and, unless value is NULL, V(x) into *value. Returns 0 when x is inside\n"
    << " * the training box, 1 when it is outside it or not finite (u and V are computed\n"
    << " * anyway; outside the box V is the features' extrapolation). */\n"
    << "int " << p << "_policy(const double x[" << n << "], double u[" << m
    << "], double* value);\n"
    << "/* The same in float throughout. */\n"
    << "int " << p << "_policyf(const float x[" << n << "], float u[" << m << "], float* value);\n";
  if (out->input_matrix_hook) {
    h << "\n/* Supplied by the user: the problem's input matrix B(x), n x m row-major (b[i * " << m
      << " + k]). */\n"
      << "void " << p << "_input_matrix(const double x[" << n << "], double b[" << n * m
      << "]);\n"
      << "void " << p << "_input_matrixf(const float x[" << n << "], float b[" << n * m
      << "]);\n";
  }
  h << "\n#ifdef __cplusplus\n}\n#endif\n\n#endif /* " << guard << " */\n";

  std::ostringstream c;
  c << "/* Generated by xtfc_export; see " << p << ".h. */\n"
    << "#include \"" << p << ".h\"\n\n#include <math.h>\n";
  Constants(c, spec, folded, dbl);
  Constants(c, spec, folded, flt);
  Function(c, spec, folded, p, dbl);
  Function(c, spec, folded, p, flt);
  out->header = h.str();
  out->source = c.str();
  return true;
}

}  // namespace xtfc
