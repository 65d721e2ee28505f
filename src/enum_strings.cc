#include "src/enum_strings.h"

#include "xtfc/activation.h"
#include "xtfc/control.h"
#include "xtfc/hjb_residual.h"
#include "xtfc/sampling.h"
#include "xtfc/solver.h"
#include "xtfc/training_region.h"
#include "xtfc/value_model.h"

namespace xtfc {
namespace {

const std::pair<const char*, Activation> kActivations[] = {
    {"swish", Activation::kSwish},
    {"tanh", Activation::kTanh},
};
const std::pair<const char*, OriginConstraint> kOriginConstraints[] = {
    {"value", OriginConstraint::kValue},
    {"value_and_gradient", OriginConstraint::kValueAndGradient},
    {"value_gradient_hessian", OriginConstraint::kValueGradientHessian},
};
const std::pair<const char*, Basis> kBases[] = {
    {"neurons", Basis::kNeurons},
    {"spline", Basis::kSpline},
};
const std::pair<const char*, ControlLimitType> kControlLimitTypes[] = {
    {"none", ControlLimitType::kNone},
    {"clip", ControlLimitType::kClip},
    {"tanh", ControlLimitType::kTanh},
};
const std::pair<const char*, Sampling> kSamplings[] = {
    {"uniform", Sampling::kUniform},
    {"sobol", Sampling::kSobol},
    {"halton", Sampling::kHalton},
    {"grid", Sampling::kGrid},
};
const std::pair<const char*, JacobianType> kJacobianTypes[] = {
    {"structured", JacobianType::kStructured},
    {"autodiff", JacobianType::kAutoDiff},
};
const std::pair<const char*, ResidualWeighting> kResidualWeightings[] = {
    {"uniform", ResidualWeighting::kUniform},
    {"relative", ResidualWeighting::kRelative},
};
const std::pair<const char*, TrainingRegion> kTrainingRegions[] = {
    {"domain", TrainingRegion::kDomain},
    {"trajectories", TrainingRegion::kTrajectories},
};
const std::pair<const char*, WarmStart> kWarmStarts[] = {
    {"none", WarmStart::kNone},
    {"quadratic", WarmStart::kQuadratic},
    {"lqr", WarmStart::kLqr},
};

const std::pair<const char*, SolveOutcome> kSolveOutcomes[] = {
    {"failed", SolveOutcome::kFailed},
    {"converged", SolveOutcome::kConverged},
    {"converged_before_refinement", SolveOutcome::kConvergedBeforeRefinement},
    {"kept_last_accepted_point", SolveOutcome::kKeptLastAcceptedPoint},
    {"not_converged", SolveOutcome::kNotConverged},
    {"not_refined", SolveOutcome::kNotRefined},
};

const std::pair<const char*, SplineStart> kSplineStarts[] = {
    {"none", SplineStart::kNone},
    {"lqr_value", SplineStart::kLqrValue},
    {"last_value", SplineStart::kLastValue},
    {"last_value_inside", SplineStart::kLastValueInside},
};

}  // namespace

const char* SolveOutcomeToString(SolveOutcome value) {
  return internal::NameOf(value, kSolveOutcomes);
}
const char* SplineStartToString(SplineStart value) {
  return internal::NameOf(value, kSplineStarts);
}

bool StringToActivation(std::string value, Activation* out) {
  return internal::LookUp(std::move(value), kActivations, out);
}
const char* ActivationToString(Activation value) { return internal::NameOf(value, kActivations); }

bool StringToOriginConstraint(std::string value, OriginConstraint* out) {
  return internal::LookUp(std::move(value), kOriginConstraints, out);
}
const char* OriginConstraintToString(OriginConstraint value) {
  return internal::NameOf(value, kOriginConstraints);
}

bool StringToBasis(std::string value, Basis* out) {
  return internal::LookUp(std::move(value), kBases, out);
}
const char* BasisToString(Basis value) { return internal::NameOf(value, kBases); }

bool StringToControlLimitType(std::string value, ControlLimitType* out) {
  return internal::LookUp(std::move(value), kControlLimitTypes, out);
}
const char* ControlLimitTypeToString(ControlLimitType value) {
  return internal::NameOf(value, kControlLimitTypes);
}

bool StringToSampling(std::string value, Sampling* out) {
  return internal::LookUp(std::move(value), kSamplings, out);
}
const char* SamplingToString(Sampling value) { return internal::NameOf(value, kSamplings); }

bool StringToJacobianType(std::string value, JacobianType* out) {
  return internal::LookUp(std::move(value), kJacobianTypes, out);
}
const char* JacobianTypeToString(JacobianType value) {
  return internal::NameOf(value, kJacobianTypes);
}

bool StringToResidualWeighting(std::string value, ResidualWeighting* out) {
  return internal::LookUp(std::move(value), kResidualWeightings, out);
}
const char* ResidualWeightingToString(ResidualWeighting value) {
  return internal::NameOf(value, kResidualWeightings);
}

bool StringToTrainingRegion(std::string value, TrainingRegion* out) {
  return internal::LookUp(std::move(value), kTrainingRegions, out);
}
const char* TrainingRegionToString(TrainingRegion value) {
  return internal::NameOf(value, kTrainingRegions);
}

bool StringToWarmStart(std::string value, WarmStart* out) {
  return internal::LookUp(std::move(value), kWarmStarts, out);
}
const char* WarmStartToString(WarmStart value) { return internal::NameOf(value, kWarmStarts); }

}  // namespace xtfc
