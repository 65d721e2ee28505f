// The paper's problems (and the attitude problem and the six-state exact family) by name: the one name -> type map, for the tools that meet a problem only
// as a name (a saved model's, a flag's).
//
//   VisitProblem(name, [&](auto problem) { using Problem = decltype(problem); ... });
//
// Adding a problem: its header, a ProblemName specialisation and a word in PaperProblems.

#ifndef XTFC_PROBLEMS_REGISTRY_H_
#define XTFC_PROBLEMS_REGISTRY_H_

#include <string>
#include <vector>

#include "problems/attitude.h"
#include "problems/detumbling.h"
#include "problems/double_integrator.h"
#include "problems/exact_family.h"
#include "problems/nonlinear.h"
#include "problems/pendulum.h"

namespace xtfc::cli {

template <typename... Problems>
struct ProblemList {};

using PaperProblems =
    ProblemList<DoubleIntegrator, Nonlinear, Pendulum, Detumbling, Attitude, ExactFamily6>;

template <typename Problem>
const char* ProblemName();
template <>
inline const char* ProblemName<DoubleIntegrator>() { return "double_integrator"; }
template <>
inline const char* ProblemName<Nonlinear>() { return "nonlinear"; }
template <>
inline const char* ProblemName<Pendulum>() { return "pendulum"; }
template <>
inline const char* ProblemName<Detumbling>() { return "detumbling"; }
template <>
inline const char* ProblemName<Attitude>() { return "attitude"; }
template <>
inline const char* ProblemName<ExactFamily6>() { return "exact6"; }

// Calls visit(Problem()) for the problem called name; false if there is none.
template <typename Visitor, typename... Problems>
bool VisitProblem(ProblemList<Problems...>, const std::string& name, Visitor&& visit) {
  return ((name == ProblemName<Problems>() ? (visit(Problems()), true) : false) || ...);
}
template <typename Visitor>
bool VisitProblem(const std::string& name, Visitor&& visit) {
  return VisitProblem(PaperProblems(), name, std::forward<Visitor>(visit));
}

// Calls visit(Problem()) for every problem.
template <typename Visitor, typename... Problems>
void ForEachProblem(ProblemList<Problems...>, Visitor&& visit) {
  (visit(Problems()), ...);
}
template <typename Visitor>
void ForEachProblem(Visitor&& visit) {
  ForEachProblem(PaperProblems(), std::forward<Visitor>(visit));
}

template <typename... Problems>
std::vector<std::string> ProblemNames(ProblemList<Problems...>) {
  return {ProblemName<Problems>()...};
}
inline std::vector<std::string> ProblemNames() { return ProblemNames(PaperProblems()); }

}  // namespace xtfc::cli

#endif  // XTFC_PROBLEMS_REGISTRY_H_
