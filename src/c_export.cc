#include "xtfc/c_export.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "src/inline_exp.h"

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

// The neurons are padded with zero neurons (w = 0, b = 0, beta = 0: exactly no contribution)
// to a whole number of blocks. A block is kLanes-aligned, so that every loop over it has a trip
// count that vectorises without a remainder loop, and at most kMaxBlock neurons, so that its four
// arrays stay small on the stack.
constexpr int kLanes = 16;
constexpr int kMaxBlock = 128;

struct Blocking {
  int block;   // neurons per block
  int padded;  // neurons with the padding, a multiple of block
};

// The block size that pads the least (the larger block on a tie).
Blocking ChooseBlocking(int num_hidden) {
  Blocking best{kLanes, 0};
  for (int block = kLanes; block <= kMaxBlock; block += kLanes) {
    const int padded = (num_hidden + block - 1) / block * block;
    if (best.padded == 0 || padded <= best.padded) best = {block, padded};
  }
  return best;
}

// exp's polynomial coefficients, k = 0 .. count - 1.
std::vector<double> ExpCoefficients(int count) {
  std::vector<double> c(count);
  for (int k = 0; k < count; ++k) c[k] = internal::ExpCoefficient(k);
  return c;
}

// sum_k c_k r^k by Estrin's scheme, whose dependency chain is log2(count) deep instead of count
// (Horner's), with powers named r, r2, r4, r8.
std::string Estrin(const std::vector<double>& c, const Scalar& s) {
  std::vector<std::string> terms;
  for (double v : c) terms.push_back(Literal(v, s));
  std::string power = "r";
  for (int level = 0; terms.size() > 1; ++level) {
    std::vector<std::string> next;
    for (size_t i = 0; i < terms.size(); i += 2) {
      next.push_back(i + 1 < terms.size()
                         ? "(" + terms[i] + " + " + power + " * " + terms[i + 1] + ")"
                         : terms[i]);
    }
    terms = next;
    power = "r" + std::to_string(2 << level);
  }
  return terms[0];
}

// Emits "name[0][index] * x[0] + ..." as statements of at most 8 terms, so that long states
// do not make one expression of n terms.
void WeightedSum(std::ostream& out, const std::string& target, const std::string& first,
                 const std::string& term, int n, const std::string& indent) {
  for (int i0 = 0; i0 < n; i0 += 8) {
    out << indent << target << (i0 == 0 ? " = " + first : " +=");
    for (int i = i0; i < std::min(n, i0 + 8); ++i) {
      std::string t = term;
      for (size_t at = t.find('@'); at != std::string::npos; at = t.find('@', at)) {
        t.replace(at, 1, std::to_string(i));
      }
      out << (i == i0 && i0 > 0 ? " " : " + ") << t;
    }
    out << ";\n";
  }
}

// The neurons' pass: V's and grad V's sums over the neurons, added to *v and g. Its loops have
// no calls and, but for the clamp's, no branches, so a vectorising compiler (gcc -O2 is one)
// makes them SIMD: exp is inline_exp.h's, written out, instead of math.h's, and the sums are
// kept in kLanes partial sums.
void Neurons(std::ostream& out, const CExportSpec& spec, const FoldedValue& f,
             const std::string& prefix, const Scalar& s) {
  const int n = spec.num_states;
  const Blocking blocking = ChooseBlocking(f.num_hidden());
  const std::string t = s.type, x = s.suffix, bits = prefix + "_bits" + x;
  const bool tanh = f.activation() == Activation::kTanh;
  // inline_exp.h's constants, the same as the library's.
  using D = internal::InlineExp<double>;
  using F = internal::InlineExp<float>;
  const auto constant = [&](double d, float f) { return Literal(s.is_float ? f : d, s); };
  const std::string limit = constant(D::kLimit, F::kLimit);
  const std::string magic = constant(D::kMagic, F::kMagic);
  const std::string log2e = constant(D::kLog2e, F::kLog2e);
  const std::string ln2_hi = constant(D::kLn2Hi, F::kLn2Hi);
  const std::string ln2_lo = constant(D::kLn2Lo, F::kLn2Lo);
  const std::string shift = std::to_string(s.is_float ? F::kMantissaBits : D::kMantissaBits);
  const std::string one_bits = s.is_float ? "0x3f800000u" : "0x3ff0000000000000ull";
  static_assert(F::kOne == 0x3f800000u && D::kOne == 0x3ff0000000000000ull, "");
  const std::string one = s.is_float ? "1.0f" : "1.0";
  const std::string two = s.is_float ? "2.0f" : "2.0";
  const int degree = s.is_float ? F::kDegree : D::kDegree;
  const int block = blocking.block;
  out << "\n" << prefix << "_SIMD static void " << prefix << "_neurons" << x << "(const " << t
      << " x[" << n << "], " << t << "* value, " << t << " g[" << n << "]) {\n"
      << "  " << t << " z[" << block << "], e[" << block << "], s[" << block << "], d[" << block
      << "], sv[" << kLanes << "], sg[" << n << "][" << kLanes << "];\n"
      << "  int b, i, j, l;\n"
      << "  for (l = 0; l < " << kLanes << "; ++l) {\n"
      << "    sv[l] = 0;\n"
      << "    for (i = 0; i < " << n << "; ++i) sg[i][l] = 0;\n"
      << "  }\n"
      << "  for (b = 0; b < " << blocking.padded << "; b += " << block << ") {\n"
      << "    for (j = 0; j < " << block << "; ++j) {\n";
  WeightedSum(out, "z[j]", "bias" + x + "[b + j]", "weight" + x + "[@][b + j] * x[@]", n,
              "      ");
  out << "    }\n"
      << "    for (j = 0; j < " << block << "; ++j) {\n"
      << "      " << t << " a = " << (tanh ? "-" + two + " * " : "-") << "slope" << x
      << " * z[j];\n"
      << "      if (a > " << limit << ") a = " << limit << ";\n"
      << "      if (a < -" << limit << ") a = -" << limit << ";\n"
      << "      e[j] = a;\n"
      << "    }\n"
      << "    for (j = 0; j < " << block << "; ++j) {\n"
      << "      const " << t << " a = e[j];\n"
      << "      " << t << " k, r, r2, r4" << (s.is_float ? "" : ", r8") << ", q;\n"
      << "      " << bits << " p;\n"
      << "      p.f = a * " << log2e << " + " << magic << ";\n"
      << "      k = p.f - " << magic << ";\n"
      << "      r = (a - k * " << ln2_hi << ") - k * " << ln2_lo << ";\n"
      << "      r2 = r * r;\n"
      << "      r4 = r2 * r2;\n";
  if (!s.is_float) out << "      r8 = r4 * r4;\n";
  out << "      p.u = (p.u << " << shift << ") + " << one_bits << ";\n"
      << "      q = " << one << " / (" << one << " + p.f * " << Estrin(ExpCoefficients(degree + 1), s)
      << ");\n";
  if (tanh) {
    // q = 1 / (1 + exp(-2 slope z)), tanh(slope z) = 2 q - 1.
    out << "      q = " << two << " * q - " << one << ";\n"
        << "      s[j] = beta" << x << "[b + j] * q;\n"
        << "      d[j] = beta" << x << "[b + j] * slope" << x << " * (" << one << " - q * q);\n";
  } else {
    // q = 1 / (1 + exp(-slope z)), the sigmoid.
    out << "      s[j] = beta" << x << "[b + j] * z[j] * q;\n"
        << "      d[j] = beta" << x << "[b + j] * q * (" << one << " + slope" << x << " * z[j] * ("
        << one << " - q));\n";
  }
  out << "    }\n"
      << "    for (j = 0; j < " << block << "; j += " << kLanes << ") {\n"
      << "      for (l = 0; l < " << kLanes << "; ++l) {\n"
      << "        sv[l] += s[j + l];\n";
  for (int i = 0; i < n; ++i) {
    out << "        sg[" << i << "][l] += d[j + l] * weight" << x << "[" << i << "][b + j + l];\n";
  }
  out << "      }\n"
      << "    }\n"
      << "  }\n"
      << "  for (l = 0; l < " << kLanes << "; ++l) {\n"
      << "    *value += sv[l];\n"
      << "    for (i = 0; i < " << n << "; ++i) g[i] += sg[i][l];\n"
      << "  }\n"
      << "}\n";
}

void Function(std::ostream& out, const CExportSpec& spec, const FoldedValue& f,
              const std::string& prefix, const Scalar& s) {
  const int n = spec.num_states, m = spec.num_controls;
  const std::string t = s.type, x = s.suffix;
  const std::string tanh_fn = s.is_float ? "tanhf" : "tanh";
  const std::string two = s.is_float ? "2.0f" : "2.0";
  Neurons(out, spec, f, prefix, s);
  out << "\nint " << prefix << "_policy" << x << "(const " << t << " x[" << n << "], " << t
      << " u[" << m << "], " << t << "* value) {\n"
      << "  " << t << " g[" << n << "];\n"
      << "  " << t << " v = -offset" << x << ";\n"
      << "  int i, k, outside = 0;\n"
      << "  for (i = 0; i < " << n << "; ++i) {\n"
      << "    " << t << " qx = 0;\n"
      << "    for (k = 0; k < " << n << "; ++k) qx += quadratic" << x << "[i][k] * x[k];\n"
      << "    v += x[i] * (qx - linear" << x << "[i]);\n"
      << "    g[i] = " << two << " * qx - linear" << x << "[i];\n"
      << "    /* Written so that NaN counts as outside. */\n"
      << "    if (!(x[i] >= box_lower" << x << "[i] && x[i] <= box_upper" << x << "[i])) outside = 1;\n"
      << "  }\n"
      << "  " << prefix << "_neurons" << x << "(x, &v, g);\n";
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
  const Blocking blocking = ChooseBlocking(f.num_hidden());
  const int pad = blocking.padded - f.num_hidden();
  Eigen::VectorXd bias(blocking.padded), beta(blocking.padded);
  bias << f.biases(), Eigen::VectorXd::Zero(pad);
  beta << f.beta(), Eigen::VectorXd::Zero(pad);
  // weight[i][j] is component i of neuron j's w: a block reads contiguous rows.
  Eigen::MatrixXd weight = Eigen::MatrixXd::Zero(spec.num_states, blocking.padded);
  weight.leftCols(f.num_hidden()) = f.weights().transpose();
  out << "\n/* " << s.type << " */\n";
  out << "static const " << s.type << " slope" << s.suffix << " = " << Literal(f.slope(), s)
      << ";\n";
  out << "static const " << s.type << " offset" << s.suffix << " = " << Literal(f.offset(), s)
      << ";\n";
  Array(out, "box_lower", spec.lower, false, s);
  Array(out, "box_upper", spec.upper, false, s);
  Array(out, "quadratic", f.quadratic(), true, s);
  Array(out, "linear", f.linear(), false, s);
  Array(out, "bias", bias, false, s);
  Array(out, "beta", beta, false, s);
  Array(out, "weight", weight, true, s);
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
    << "#include \"" << p << ".h\"\n\n#include <math.h>\n\n"
    << "/* The neurons' pass is compiled for AVX-512, AVX2 and baseline x86-64 and the best the\n"
    << " * processor has is chosen when the program starts (gcc and clang on glibc; define\n"
    << " * XTFC_NO_TARGET_CLONES to compile it once, for the flags given). */\n"
    << "#if defined(__GNUC__) && defined(__x86_64__) && defined(__GLIBC__) && \\\n"
    << "    !defined(XTFC_NO_TARGET_CLONES)\n"
    << "#define " << p << "_SIMD __attribute__((target_clones(\"avx512f\", \"avx2\", \"default\")))\n"
    << "#else\n#define " << p << "_SIMD\n#endif\n\n"
    << "/* exp's 2^k is built in the bits of a double (float). */\n"
    << "typedef union { double f; unsigned long long u; } " << p << "_bits;\n"
    << "typedef union { float f; unsigned int u; } " << p << "_bitsf;\n"
    << "typedef char " << p << "_bits_are_64[sizeof(unsigned long long) == sizeof(double) ? 1 : -1];\n"
    << "typedef char " << p << "_bitsf_are_32[sizeof(unsigned int) == sizeof(float) ? 1 : -1];\n";
  Constants(c, spec, folded, dbl);
  Constants(c, spec, folded, flt);
  Function(c, spec, folded, p, dbl);
  Function(c, spec, folded, p, flt);
  out->header = h.str();
  out->source = c.str();
  return true;
}

}  // namespace xtfc
