#include "xtfc/model_io.h"

#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <tuple>

#include "nlohmann/json.hpp"

namespace xtfc {
namespace {

using nlohmann::json;

json VectorToJson(const Eigen::VectorXd& v) {
  json a = json::array();
  for (int i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

// Reads a JSON array of `size` finite numbers (size < 0: any length).
bool JsonToVector(const json& j, const char* name, int size, Eigen::VectorXd* v,
                  std::string* error) {
  if (!j.is_array() || (size >= 0 && static_cast<int>(j.size()) != size)) {
    *error = std::string("'") + name + "' must be an array of " +
             (size >= 0 ? std::to_string(size) : std::string("n")) + " numbers";
    return false;
  }
  v->resize(static_cast<int>(j.size()));
  for (size_t i = 0; i < j.size(); ++i) {
    if (!j[i].is_number() || !std::isfinite(j[i].get<double>())) {
      *error = std::string("'") + name + "' holds a non-finite or non-numeric entry at " +
               std::to_string(i);
      return false;
    }
    (*v)[static_cast<int>(i)] = j[i].get<double>();
  }
  return true;
}

json MapToJson(const std::map<std::string, std::string>& m) {
  json j = json::object();
  for (const auto& [k, v] : m) j[k] = v;
  return j;
}

bool JsonToMap(const json& j, const char* name, std::map<std::string, std::string>* m,
               std::string* error) {
  if (!j.is_object()) {
    *error = std::string("'") + name + "' must be an object of strings";
    return false;
  }
  m->clear();
  for (const auto& [k, v] : j.items()) {
    if (!v.is_string()) {
      *error = std::string("'") + name + "." + k + "' must be a string";
      return false;
    }
    (*m)[k] = v.get<std::string>();
  }
  return true;
}

}  // namespace

std::string ModelText(const SavedModel& saved) {
  const ValueModel& model = saved.model;
  const ValueModelOptions& o = model.options();
  json j;
  j["format_version"] = kModelFormatVersion;
  j["problem"] = saved.problem;
  j["problem_parameters"] = MapToJson(saved.problem_parameters);
  j["training_settings"] = MapToJson(saved.training_settings);
  j["num_states"] = model.num_states();
  j["num_controls"] = saved.num_controls;
  j["num_hidden"] = model.num_hidden();
  j["domain"] = {{"lower", VectorToJson(saved.domain_lower)},
                 {"upper", VectorToJson(saved.domain_upper)}};
  const bool trained = saved.training_lower.size() == saved.domain_lower.size() &&
                       saved.training_upper.size() == saved.domain_upper.size();
  j["training_box"] = {
      {"lower", VectorToJson(trained ? saved.training_lower : saved.domain_lower)},
      {"upper", VectorToJson(trained ? saved.training_upper : saved.domain_upper)}};
  j["basis"] = BasisToString(o.basis);
  if (model.is_spline()) {
    const SplineGrid& grid = model.grid();
    json cells = json::array();
    for (int i = 0; i < grid.num_states(); ++i) cells.push_back(grid.cells()[i]);
    j["spline_grid"] = {{"lower", VectorToJson(grid.lower())},
                        {"upper", VectorToJson(grid.upper())},
                        {"cells", cells}};
    j["spline_spacing"] = o.spline_spacing;
  }
  j["activation"] = ActivationToString(o.activation);
  j["slope"] = o.slope;
  j["origin_constraint"] = OriginConstraintToString(o.origin_constraint);
  j["weight_scale"] = o.weight_scale;
  j["bias_scale"] = o.bias_scale;
  j["seed"] = o.seed;
  json weights = json::array();
  for (int r = 0; r < model.weights().rows(); ++r) {
    weights.push_back(VectorToJson(model.weights().row(r).transpose()));
  }
  j["weights"] = weights;
  j["biases"] = VectorToJson(model.biases());
  j["beta"] = VectorToJson(model.beta());
  json quadratic = json::array();
  for (int r = 0; r < model.num_states(); ++r) {
    quadratic.push_back(VectorToJson(model.quadratic().row(r).transpose()));
  }
  j["quadratic"] = quadratic;
  return j.dump(1) + "\n";
}

bool SaveModel(const std::string& path, const SavedModel& saved, std::string* error) {
  const std::string temporary = path + ".tmp." + std::to_string(getpid());
  {
    std::ofstream out(temporary, std::ios::trunc);
    out << ModelText(saved);
    out.close();
    if (!out) {
      std::remove(temporary.c_str());
      *error = "cannot write " + temporary + ": " + std::strerror(errno);
      return false;
    }
  }
  if (std::rename(temporary.c_str(), path.c_str()) != 0) {
    *error = "cannot rename " + temporary + " to " + path + ": " + std::strerror(errno);
    std::remove(temporary.c_str());
    return false;
  }
  return true;
}

bool LoadModel(const std::string& path, SavedModel* saved, std::string* error) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    *error = path + " is a directory, not a model file";
    return false;
  }
  std::ifstream in(path);
  if (!in) {
    *error = "cannot open " + path + ": " + std::strerror(errno);
    return false;
  }
  // Parse without exceptions: a malformed file yields a discarded value.
  const json j = json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) {
    *error = path + " is not valid JSON (truncated or corrupted?)";
    return false;
  }
  auto fail = [&](const std::string& why) {
    *error = path + ": " + why;
    return false;
  };
  if (!j.contains("format_version") || !j["format_version"].is_number_integer()) {
    return fail("no format_version: not an xtfc model file");
  }
  // Read wide: get<int>() would take 4294967297 for 1.
  if (j["format_version"].get<int64_t>() != kModelFormatVersion) {
    return fail("format_version " + std::to_string(j["format_version"].get<int64_t>()) +
                " is not supported (this build reads " + std::to_string(kModelFormatVersion) +
                ")");
  }
  for (const char* key : {"problem", "activation", "origin_constraint"}) {
    if (!j.contains(key) || !j[key].is_string()) return fail(std::string("missing '") + key + "'");
  }
  // Sizes are read wide and bounded before anything is allocated: a 3 KB file must not be able to
  // ask for gigabytes. The neurons are bounded by the rows the file holds (checked below), the
  // states by kMaxModelStates, since V's quadratic part is n x n.
  for (const char* key : {"num_states", "num_controls", "num_hidden"}) {
    if (!j.contains(key) || !j[key].is_number_integer() || j[key].get<int64_t>() <= 0 ||
        j[key].get<int64_t>() > std::numeric_limits<int>::max()) {
      return fail(std::string("'") + key + "' must be a positive integer");
    }
  }
  if (j["num_states"].get<int64_t>() > kMaxModelStates) {
    return fail("'num_states' must be at most " + std::to_string(kMaxModelStates));
  }
  for (const char* key : {"slope", "weight_scale", "bias_scale"}) {
    if (!j.contains(key) || !j[key].is_number() || !std::isfinite(j[key].get<double>())) {
      return fail(std::string("'") + key + "' must be a finite number");
    }
  }
  const int n = j["num_states"].get<int>();
  const int num_hidden = j["num_hidden"].get<int>();
  ValueModelOptions options;
  options.num_hidden = num_hidden;
  if (!StringToActivation(j["activation"].get<std::string>(), &options.activation)) {
    return fail("unknown activation '" + j["activation"].get<std::string>() + "'");
  }
  if (!StringToOriginConstraint(j["origin_constraint"].get<std::string>(),
                                &options.origin_constraint)) {
    return fail("unknown origin_constraint '" + j["origin_constraint"].get<std::string>() + "'");
  }
  options.slope = j["slope"].get<double>();
  options.weight_scale = j["weight_scale"].get<double>();
  options.bias_scale = j["bias_scale"].get<double>();
  if (j.contains("seed") && j["seed"].is_number_unsigned()) options.seed = j["seed"].get<uint64_t>();
  // A file without a basis is a neuron model: that is what every such file holds.
  if (j.contains("basis") &&
      (!j["basis"].is_string() || !StringToBasis(j["basis"].get<std::string>(), &options.basis))) {
    return fail("'basis' must be \"neurons\" or \"spline\"");
  }
  if (j.contains("spline_spacing")) {
    if (!j["spline_spacing"].is_number()) return fail("'spline_spacing' must be a number");
    options.spline_spacing = j["spline_spacing"].get<double>();
  }
  std::string reason;
  if (!options.IsValid(&reason)) return fail(reason);
  SplineGrid grid;
  if (options.basis == Basis::kSpline) {
    if (n > kMaxSplineStates) {
      return fail("a spline model has at most " + std::to_string(kMaxSplineStates) + " states");
    }
    const json* box = j.contains("spline_grid") ? &j["spline_grid"] : nullptr;
    Eigen::VectorXd lower, upper;
    if (box == nullptr || !box->is_object() || !box->contains("lower") ||
        !box->contains("upper") || !box->contains("cells") ||
        !JsonToVector((*box)["lower"], "spline_grid.lower", n, &lower, &reason) ||
        !JsonToVector((*box)["upper"], "spline_grid.upper", n, &upper, &reason)) {
      return fail(reason.empty() ? "'spline_grid' must have 'lower', 'upper' and 'cells'"
                                 : reason);
    }
    const json& cells_json = (*box)["cells"];
    Eigen::VectorXi cells(n);
    if (!cells_json.is_array() || static_cast<int>(cells_json.size()) != n) {
      return fail("'spline_grid.cells' must be " + std::to_string(n) + " positive integers");
    }
    for (int i = 0; i < n; ++i) {
      if (!cells_json[i].is_number_integer() || cells_json[i].get<int64_t>() < 1 ||
          cells_json[i].get<int64_t>() > kMaxSplineCoefficients) {
        return fail("'spline_grid.cells' must be " + std::to_string(n) + " positive integers");
      }
      cells[i] = cells_json[i].get<int>();
      if (!(lower[i] < upper[i])) {
        return fail("'spline_grid': lower[" + std::to_string(i) + "] is not below upper[" +
                    std::to_string(i) + "]");
      }
    }
    const double count = SplineGrid::CountCoefficients(cells);
    if (!(count <= kMaxSplineCoefficients)) {
      return fail("'spline_grid' has more than " +
                  std::to_string(static_cast<long long>(kMaxSplineCoefficients)) +
                  " coefficients");
    }
    if (count != num_hidden) {
      return fail("'num_hidden' must be the spline grid's coefficients, prod(cells + 3) = " +
                  std::to_string(static_cast<long long>(count)));
    }
    grid = SplineGrid(lower, upper, cells);
  }

  Eigen::VectorXd biases, beta, row;
  auto rows_of = [&](const json& rows, int count) {
    if (!rows.is_array() || static_cast<int64_t>(rows.size()) != count) return false;
    for (const json& r : rows) {
      if (!r.is_array() || static_cast<int64_t>(r.size()) != n) return false;
    }
    return true;
  };
  const int num_neurons = options.basis == Basis::kSpline ? 0 : num_hidden;
  if (!j.contains("weights") || !rows_of(j["weights"], num_neurons)) {
    return fail("'weights' must be " + std::to_string(num_neurons) + " rows of " +
                std::to_string(n) + " numbers");
  }
  Eigen::MatrixXd weights(num_neurons, n);
  for (int r = 0; r < num_neurons; ++r) {
    if (!JsonToVector(j["weights"][r], "weights row", n, &row, &reason)) return fail(reason);
    weights.row(r) = row.transpose();
  }
  if (!j.contains("biases") ||
      !JsonToVector(j["biases"], "biases", num_neurons, &biases, &reason)) {
    return fail(j.contains("biases") ? reason : "missing 'biases'");
  }
  if (!j.contains("beta") || !JsonToVector(j["beta"], "beta", num_hidden, &beta, &reason)) {
    return fail(j.contains("beta") ? reason : "missing 'beta'");
  }
  if (!j.contains("domain") || !j["domain"].is_object() || !j["domain"].contains("lower") ||
      !j["domain"].contains("upper") ||
      !JsonToVector(j["domain"]["lower"], "domain.lower", n, &saved->domain_lower, &reason) ||
      !JsonToVector(j["domain"]["upper"], "domain.upper", n, &saved->domain_upper, &reason)) {
    return fail(reason.empty() ? "missing 'domain'" : reason);
  }
  saved->training_lower = saved->domain_lower;
  saved->training_upper = saved->domain_upper;
  if (j.contains("training_box")) {
    const json& box = j["training_box"];
    if (!box.is_object() || !box.contains("lower") || !box.contains("upper") ||
        !JsonToVector(box["lower"], "training_box.lower", n, &saved->training_lower, &reason) ||
        !JsonToVector(box["upper"], "training_box.upper", n, &saved->training_upper, &reason)) {
      return fail(reason.empty() ? "'training_box' must have 'lower' and 'upper'" : reason);
    }
  }
  // Every box must have lower < upper along each axis: starts, grids and training-box warnings
  // are drawn from them.
  for (const auto& [name, lower, upper] :
       {std::tuple<const char*, const Eigen::VectorXd&, const Eigen::VectorXd&>{
            "domain", saved->domain_lower, saved->domain_upper},
        {"training_box", saved->training_lower, saved->training_upper}}) {
    for (int i = 0; i < n; ++i) {
      if (!(lower[i] < upper[i])) {
        return fail(std::string("'") + name + "': lower[" + std::to_string(i) +
                    "] is not below upper[" + std::to_string(i) + "]");
      }
    }
  }
  if (!j.contains("problem_parameters") ||
      !JsonToMap(j["problem_parameters"], "problem_parameters", &saved->problem_parameters,
                 &reason) ||
      !j.contains("training_settings") ||
      !JsonToMap(j["training_settings"], "training_settings", &saved->training_settings,
                 &reason)) {
    return fail(reason.empty() ? "missing 'problem_parameters' or 'training_settings'" : reason);
  }
  // The fixed quadratic part of V (value_model.h): required with the Hessian constraint, whose V
  // is wrong without it; zero when absent otherwise (files written before it existed).
  Eigen::MatrixXd quadratic = Eigen::MatrixXd::Zero(n, n);
  if (j.contains("quadratic")) {
    if (!rows_of(j["quadratic"], n)) {
      return fail("'quadratic' must be " + std::to_string(n) + " rows of " + std::to_string(n) +
                  " numbers");
    }
    for (int r = 0; r < n; ++r) {
      if (!JsonToVector(j["quadratic"][r], "quadratic row", n, &row, &reason)) return fail(reason);
      quadratic.row(r) = row.transpose();
    }
  } else if (options.origin_constraint == OriginConstraint::kValueGradientHessian) {
    return fail("missing 'quadratic' (needed by origin_constraint value_gradient_hessian)");
  }
  saved->problem = j["problem"].get<std::string>();
  saved->num_controls = j["num_controls"].get<int>();
  saved->model = options.basis == Basis::kSpline ? ValueModel(options, grid, beta)
                                                 : ValueModel(options, weights, biases, beta);
  saved->model.set_quadratic(quadratic);
  return true;
}

}  // namespace xtfc
