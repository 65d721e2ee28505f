// Saving and loading a trained value model, so a controller trained once can be evaluated
// elsewhere (xtfc_eval, or your own program with Policy).
//
// The file is JSON: {"format_version": 1, "problem": name, "problem_parameters": {...},
// "training_settings": {...}, "num_states", "num_controls", "domain": {"lower", "upper"},
// "training_box": {"lower", "upper"}, "activation", "slope", "origin_constraint", "weight_scale",
// "bias_scale", "seed", "weights" (N rows of n), "biases" (N), "beta" (N), "quadratic" (n rows
// of n), "basis" ("neurons" or "spline"; files without it are the neurons')}; a spline model
// also has "spline_grid": {"lower", "upper", "cells"} and "spline_spacing", no weights or biases,
// and its N is the grid's coefficients, prod(cells + 3). Numbers are written with 17 significant
// digits, so a loaded model reproduces the saved one's V and u bit for bit. The parameters and
// settings are string maps (flag name -> value): how the problem was built and trained.
//
//   xtfc::SavedModel saved{"pendulum", parameters, settings, lower, upper, m, model};
//   if (!xtfc::SaveModel("model.json", saved, &error)) ...
//   xtfc::SavedModel loaded;
//   if (!xtfc::LoadModel("model.json", &loaded, &error)) ...

#ifndef XTFC_MODEL_IO_H_
#define XTFC_MODEL_IO_H_

#include <map>
#include <string>

#include "Eigen/Core"
#include "xtfc/value_model.h"

namespace xtfc {

constexpr int kModelFormatVersion = 1;
// The largest state dimension a model file may declare (V's quadratic part is n x n).
constexpr int kMaxModelStates = 4096;

struct SavedModel {
  std::string problem;
  std::map<std::string, std::string> problem_parameters;
  std::map<std::string, std::string> training_settings;
  Eigen::VectorXd domain_lower;
  Eigen::VectorXd domain_upper;
  // The training box (SolverSummary::training_lower/upper): where the HJB was enforced. Files
  // without one load it as the domain.
  Eigen::VectorXd training_lower;
  Eigen::VectorXd training_upper;
  int num_controls = 0;
  ValueModel model;
};

// The file's text (JSON), for callers that write it with other files as one set.
std::string ModelText(const SavedModel& saved);

// Writes ModelText to path through a temporary file renamed into place: a failed save leaves no
// file.
bool SaveModel(const std::string& path, const SavedModel& saved, std::string* error);

// Checks the format version, every shape against num_states / num_hidden, and that every number
// is finite; a truncated, corrupted or mismatched file gives false and a one-line reason.
bool LoadModel(const std::string& path, SavedModel* saved, std::string* error);

}  // namespace xtfc

#endif  // XTFC_MODEL_IO_H_
