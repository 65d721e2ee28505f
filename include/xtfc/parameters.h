// A problem's own parameters, declared next to its struct.
//
//   struct Pendulum {
//     double mass = 1.0;
//     Eigen::Vector2d state_weight = Eigen::Vector2d::Ones();
//     void DeclareParameters(xtfc::ParameterList* p) {
//       p->Number("mass", &mass, "Mass m [kg].", xtfc::Positive());
//       p->Numbers("q_diag", &state_weight, "Diagonal of Q.", xtfc::Positive());
//     }
//   };
//
// Each parameter reads and writes one member as text, through its own check. The same
// declaration serves the command line and saved models: xtfc::cli::Main makes each parameter a
// flag of that problem's driver (and of no other), a saved model records the text, and loading
// one parses that text back through the declaration. Nothing outside the declaration can be set
// from a model file. Numbers are written in the shortest form that reads back to the same
// double, so a problem rebuilt from its text is the problem that was saved.

#ifndef XTFC_PARAMETERS_H_
#define XTFC_PARAMETERS_H_

#include <cmath>
#include <cstdint>
#include <functional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "Eigen/Core"

namespace xtfc {

// The shortest text that reads back to value ("1", "0.083333333333333329", "inf").
std::string FormatNumber(double value);
// count comma-separated numbers, row-major for a matrix.
std::string FormatNumbers(const double* values, int count);
// Exactly count comma-separated numbers; false with a reason ("expected 3 values, got 2").
bool ParseNumbers(const std::string& text, int count, std::vector<double>* values,
                  std::string* reason);

// Checks: each returns "" when a value is allowed, else why not ("must be positive"). A check of
// numbers applies to every entry of a vector or matrix parameter.
struct NumberCheck {
  double lower = -HUGE_VAL, upper = HUGE_VAL;
  bool lower_open = false;
  std::string operator()(double value) const;
};
// Finite.
inline NumberCheck AnyNumber() { return {}; }
// Finite and > 0.
inline NumberCheck Positive() { return {0.0, HUGE_VAL, true}; }
// Finite and >= 0.
inline NumberCheck NonNegative() { return {0.0, HUGE_VAL, false}; }
// Finite and in [lower, upper].
inline NumberCheck InRange(double lower, double upper) { return {lower, upper, false}; }
// A symmetric positive definite matrix (an inertia, a weight), as a whole.
std::string CheckSymmetricPositiveDefinite(const Eigen::MatrixXd& matrix);

struct Parameter {
  std::string name;  // [a-z][a-z0-9_]*
  std::string help;
  // The value as text that set reads back to the same value; "" for an alias, a parameter that
  // sets what another one records (R's diagonal, where the matrix is saved) and is never saved.
  std::function<std::string()> get;
  // Parses and checks text; false with the reason, which does not repeat the name.
  std::function<bool(const std::string& text, std::string* reason)> set;
  // A parameter (or a shared problem flag, such as "control_weight") this one cannot be given
  // with, since both set the same member.
  std::string excludes;
};

class ParameterList {
 public:
  // A scalar.
  void Number(const char* name, double* value, const char* help,
              NumberCheck check = AnyNumber(), std::function<void()> after = {});
  // An integer in [lower, upper].
  void Integer(const char* name, int* value, const char* help, int lower, int upper);
  // A seed: any unsigned 64-bit integer. after() runs once it is set (the draw it seeds).
  void Seed(const char* name, uint64_t* value, const char* help,
            std::function<void()> after = {});
  // A fixed-size vector or matrix: its entries comma-separated, row-major; each entry checked by
  // check, the whole by whole ("" or a reason); after() runs once it is set (derived members).
  template <typename Derived>
  void Numbers(const char* name, Eigen::PlainObjectBase<Derived>* value, const char* help,
               NumberCheck check = AnyNumber(),
               std::function<std::string(const Eigen::MatrixXd&)> whole = {},
               std::function<void()> after = {});
  // Any other kind, or an alias.
  void Add(Parameter parameter);

  const std::vector<Parameter>& parameters() const { return parameters_; }
  // nullptr when there is no parameter called name.
  const Parameter* Find(const std::string& name) const;

 private:
  std::vector<Parameter> parameters_;
};

// True when Problem declares parameters: void DeclareParameters(ParameterList*).
template <typename Problem, typename = void>
struct HasParameters : std::false_type {};
template <typename Problem>
struct HasParameters<Problem, std::void_t<decltype(std::declval<Problem&>().DeclareParameters(
                                  std::declval<ParameterList*>()))>> : std::true_type {};

// problem's declared parameters, bound to its members (empty for a problem that declares none).
// The list refers to *problem: use it while problem lives.
template <typename Problem>
ParameterList DeclaredParameters(Problem* problem) {
  ParameterList list;
  if constexpr (HasParameters<Problem>::value) problem->DeclareParameters(&list);
  return list;
}

template <typename Derived>
void ParameterList::Numbers(const char* name, Eigen::PlainObjectBase<Derived>* value,
                            const char* help, NumberCheck check,
                            std::function<std::string(const Eigen::MatrixXd&)> whole,
                            std::function<void()> after) {
  static_assert(Derived::RowsAtCompileTime > 0 && Derived::ColsAtCompileTime > 0,
                "a parameter has a fixed size");
  constexpr int rows = Derived::RowsAtCompileTime, cols = Derived::ColsAtCompileTime;
  Parameter p;
  p.name = name;
  p.help = help;
  p.get = [value] {
    const Eigen::Matrix<double, rows, cols, (cols == 1 ? Eigen::ColMajor : Eigen::RowMajor)>
        row_major = *value;
    return FormatNumbers(row_major.data(), rows * cols);
  };
  p.set = [value, check, whole, after](const std::string& text, std::string* reason) {
    std::vector<double> numbers;
    if (!ParseNumbers(text, rows * cols, &numbers, reason)) return false;
    for (double x : numbers) {
      *reason = check(x);
      if (!reason->empty()) return false;
    }
    const Eigen::MatrixXd parsed =
        Eigen::Map<const Eigen::Matrix<double, rows, cols,
                                       (cols == 1 ? Eigen::ColMajor : Eigen::RowMajor)>>(
            numbers.data());
    if (whole) {
      *reason = whole(parsed);
      if (!reason->empty()) return false;
    }
    *value = parsed;
    if (after) after();
    return true;
  };
  Add(std::move(p));
}

}  // namespace xtfc

#endif  // XTFC_PARAMETERS_H_
