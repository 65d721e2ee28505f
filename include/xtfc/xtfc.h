// xtfc: optimal feedback control from the Hamilton-Jacobi-Bellman equation with X-TFC and Ceres.
//
// One include for the whole public API:
//   problem.h      what a problem struct provides; validation; linearisation at the origin
//   control.h      u*(Vx) with and without box limits, the control cost g(u)
//   value_model.h  V(x) = [x^T P x +] eta(x) - eta(0) [- grad eta(0) . x ...], the ELM
//   spline_grid.h  the spline basis' tensor grid of cubic B-splines (--basis=spline)
//   sampling.h     collocation and validation points
//   hjb_residual.h the per-point Ceres residual blocks (autodiff and structured)
//   whitening.h    the same blocks on whitened coordinates beta = S^-1 R^-1 gamma
//   lqr.h          the Riccati equation of the linearisation
//   model_io.h     saving and loading a trained model (JSON)
//   parameters.h   a problem's declared parameters (flags, saved models)
//   c_export.h     a trained controller as dependency-free C99 (xtfc_export)
//   solver.h       SolverOptions, SolverSummary, Solve() and its steps
//   folded_value.h V and grad V folded for evaluation, in one pass over the neurons
//   policy.h       the learned controller u(x), one state or a batch
//   simulation.h   closed-loop simulation (Boost.Odeint) and Monte Carlo statistics
//   training_region.h  where the HJB is enforced: the domain and its closed loops' tube
//   rollout_costs.h    the closed loop's realised cost-to-go, the rollout fit's value data
//   trajectory_optimization.h  the optimal cost from one start, by multiple shooting
//   verification.h the learned V and closed loop against trajectory optimisation
//   validation.h   errors against exact solutions, HJB residual, stability, sublevel sets
//   assessment.h   all of a trained model's checks in one call (Assess)

#ifndef XTFC_XTFC_H_
#define XTFC_XTFC_H_

#include "xtfc/activation.h"
#include "xtfc/assessment.h"
#include "xtfc/c_export.h"
#include "xtfc/control.h"
#include "xtfc/folded_value.h"
#include "xtfc/hjb_residual.h"
#include "xtfc/lqr.h"
#include "xtfc/model_io.h"
#include "xtfc/parameters.h"
#include "xtfc/policy.h"
#include "xtfc/problem.h"
#include "xtfc/rollout_costs.h"
#include "xtfc/sampling.h"
#include "xtfc/simulation.h"
#include "xtfc/solver.h"
#include "xtfc/spline_grid.h"
#include "xtfc/training_region.h"
#include "xtfc/trajectory_optimization.h"
#include "xtfc/validation.h"
#include "xtfc/verification.h"
#include "xtfc/value_model.h"
#include "xtfc/whitening.h"

#endif  // XTFC_XTFC_H_
