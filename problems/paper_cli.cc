#include "problems/paper_cli.h"

namespace xtfc::cli {

bool IsRegisteredProblemDefault(const std::string& name, const std::string& value) {
  bool tolerated = false;
  ForEachProblem([&](auto problem) {
    const ParameterList defaults = DeclaredParameters(&problem);
    const Parameter* p = defaults.Find(name);
    if (p == nullptr || tolerated) return;
    decltype(problem) other;
    const ParameterList read = DeclaredParameters(&other);
    const Parameter* q = read.Find(name);
    std::string reason;
    // Read back through the declaration, so "1" and "1.0" are the same default.
    tolerated = value.empty() || (q->set(value, &reason) && q->get() == p->get());
  });
  return tolerated;
}

bool PrepareProblemFlags(const std::string& name) {
  return VisitProblem(name, [](auto problem) {
    RegisterParameterFlags(DeclaredParameters(&problem));
    ApplyDriverDefaults(problem);
  });
}

}  // namespace xtfc::cli
