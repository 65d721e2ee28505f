#include "xtfc/parameters.h"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <sstream>

#include "Eigen/Cholesky"
#include "glog/logging.h"

namespace xtfc {

std::string FormatNumber(double value) {
  char text[32];
  const std::to_chars_result r = std::to_chars(text, text + sizeof(text), value);
  return std::string(text, r.ptr);
}

std::string FormatNumbers(const double* values, int count) {
  std::string text;
  for (int i = 0; i < count; ++i) {
    if (i > 0) text += ',';
    text += FormatNumber(values[i]);
  }
  return text;
}

bool ParseNumbers(const std::string& text, int count, std::vector<double>* values,
                  std::string* reason) {
  values->clear();
  if (text.empty()) {
    *reason = "empty value";
    return false;
  }
  if (text.back() == ',') {
    *reason = "empty value after the last ','";
    return false;
  }
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    char* end = nullptr;
    errno = 0;
    const double value = std::strtod(item.c_str(), &end);
    if (item.empty() || end == item.c_str() || *end != '\0' || errno == ERANGE) {
      *reason = "'" + item + "' is not a number";
      return false;
    }
    values->push_back(value);
  }
  if (static_cast<int>(values->size()) != count) {
    *reason = "expected " + std::to_string(count) + (count == 1 ? " value" : " values") +
              ", got " + std::to_string(values->size());
    return false;
  }
  return true;
}

std::string NumberCheck::operator()(double value) const {
  const bool ok = std::isfinite(value) && (lower_open ? value > lower : value >= lower) &&
                  value <= upper;
  if (ok) return "";
  if (lower == 0 && upper == HUGE_VAL) {
    return lower_open ? "must be positive and finite" : "must be non-negative and finite";
  }
  if (lower == -HUGE_VAL && upper == HUGE_VAL) return "must be finite";
  std::ostringstream out;
  out << "must be in " << (lower_open ? "(" : "[") << lower << ", " << upper << "]";
  return out.str();
}

std::string CheckSymmetricPositiveDefinite(const Eigen::MatrixXd& matrix) {
  if (matrix.rows() != matrix.cols()) return "must be square";
  const double scale = matrix.cwiseAbs().maxCoeff();
  if (!((matrix - matrix.transpose()).cwiseAbs().maxCoeff() <= 1e-12 * scale)) {
    return "must be symmetric";
  }
  const Eigen::LLT<Eigen::MatrixXd> llt(matrix);
  if (llt.info() != Eigen::Success || !(scale > 0)) return "must be positive definite";
  return "";
}

void ParameterList::Number(const char* name, double* value, const char* help,
                           NumberCheck check, std::function<void()> after) {
  Parameter p;
  p.name = name;
  p.help = help;
  p.get = [value] { return FormatNumber(*value); };
  p.set = [value, check, after](const std::string& text, std::string* reason) {
    std::vector<double> numbers;
    if (!ParseNumbers(text, 1, &numbers, reason)) return false;
    *reason = check(numbers[0]);
    if (!reason->empty()) return false;
    *value = numbers[0];
    if (after) after();
    return true;
  };
  Add(std::move(p));
}

namespace {

// A whole decimal integer; false on anything else (signs where unsigned, spaces, overflow).
template <typename Integer>
bool ParseInteger(const std::string& text, Integer* value) {
  const char* end = text.data() + text.size();
  const std::from_chars_result r = std::from_chars(text.data(), end, *value);
  return !text.empty() && r.ec == std::errc() && r.ptr == end;
}

}  // namespace

void ParameterList::Integer(const char* name, int* value, const char* help, int lower,
                            int upper) {
  Parameter p;
  p.name = name;
  p.help = help;
  p.get = [value] { return std::to_string(*value); };
  p.set = [value, lower, upper](const std::string& text, std::string* reason) {
    int parsed = 0;
    if (!ParseInteger(text, &parsed) || parsed < lower || parsed > upper) {
      *reason = "must be an integer from " + std::to_string(lower) + " to " +
                std::to_string(upper) + ", got '" + text + "'";
      return false;
    }
    *value = parsed;
    return true;
  };
  Add(std::move(p));
}

void ParameterList::Seed(const char* name, uint64_t* value, const char* help,
                         std::function<void()> after) {
  Parameter p;
  p.name = name;
  p.help = help;
  p.get = [value] { return std::to_string(*value); };
  p.set = [value, after](const std::string& text, std::string* reason) {
    uint64_t parsed = 0;
    if (!ParseInteger(text, &parsed)) {
      *reason = "must be an unsigned 64-bit integer, got '" + text + "'";
      return false;
    }
    *value = parsed;
    if (after) after();
    return true;
  };
  Add(std::move(p));
}

void ParameterList::Add(Parameter parameter) {
  // Declarations are code: a bad one is the problem author's error, caught on first use.
  CHECK(!parameter.name.empty() && parameter.name[0] >= 'a' && parameter.name[0] <= 'z')
      << "parameter name '" << parameter.name << "' must start with a lower-case letter";
  for (char c : parameter.name) {
    CHECK((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_')
        << "parameter name '" << parameter.name << "' must be [a-z0-9_]";
  }
  CHECK(Find(parameter.name) == nullptr) << "parameter '" << parameter.name << "' declared twice";
  CHECK(parameter.get && parameter.set) << "parameter '" << parameter.name << "' needs get and set";
  parameters_.push_back(std::move(parameter));
}

const Parameter* ParameterList::Find(const std::string& name) const {
  for (const Parameter& p : parameters_) {
    if (p.name == name) return &p;
  }
  return nullptr;
}

}  // namespace xtfc
