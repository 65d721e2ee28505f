// The refinement in whitened coordinates: the same residual blocks on a better-conditioned
// parameter.
//
// The HJB Jacobian J (M x N, rows d_j(x_i) w_j . f(x_i)) of a random-feature model has a
// condition number near 1e12 after column scaling: the features are nearly collinear, and V*
// sits in J's small singular directions. That forces Levenberg-Marquardt onto an O(M N^2)
// QR factorisation per iteration, since the normal equations (cond^2 ~ 1e24) lose everything.
//
// With the QR factorisation of the column-scaled Jacobian at one point, J0 S^-1 = Q R (policy
// iteration computes it anyway; S holds J0's column norms), the change of variables
//
//   beta = S^-1 R^-1 gamma                                                     (Whitening)
//
// makes the Jacobian in gamma, J S^-1 R^-1, orthonormal at that point and close to it nearby
// (it moves only through the policy u(x)). Then conjugate gradients on the normal equations
// (Ceres' CGNR) converge in a few matrix-vector products, and dense normal equations lose no
// accuracy. The price is one triangular solve with R per Jacobian evaluation: M N^2 flops, the
// flops of forming J^T J once, at BLAS-3 speed.
//
// WhitenedHjb is a ceres::EvaluationCallback that owns the parameter block gamma and, at each
// new evaluation point, computes beta = S^-1 R^-1 gamma once; WhitenedHjbCostFunction is still
// one residual block per collocation point. Whitened Jacobian rows are made in chunks of
// kWhitenedChunk points by one LAPACK triangular solve and cached per thread, so no second
// M x N copy of the Jacobian is kept beside Ceres' own.
//
//   xtfc::Whitening whitening;                         // from a QR (solver.h)
//   xtfc::WhitenedHjb<n, m> whitened(&set, &model, &law, whitening);
//   ceres::Problem::Options problem_options;
//   problem_options.evaluation_callback = &whitened;
//   ceres::Problem problem(problem_options);
//   for (int i = 0; i < set.num_points(); ++i)
//     problem.AddResidualBlock(new xtfc::WhitenedHjbCostFunction<n, m>(&whitened, i), nullptr,
//                              whitened.gamma());

#ifndef XTFC_WHITENING_H_
#define XTFC_WHITENING_H_

#include <algorithm>
#include <cstdint>
#include <memory>
#include <vector>

#include "Eigen/Core"
#include "ceres/cost_function.h"
#include "ceres/evaluation_callback.h"
#include "glog/logging.h"
#include "xtfc/control.h"
#include "xtfc/hjb_residual.h"
#include "xtfc/value_model.h"

namespace xtfc {

// beta = S^-1 R^-1 gamma. r is N x N upper triangular (what lies below the diagonal is
// ignored), scale holds the N positive column scales S. floor is the damping the factor was made
// with, relative to unit columns: R^T R = S^-1 J0^T J0 S^-1 + floor I (+ the Tikhonov term).
struct Whitening {
  Eigen::VectorXd scale;
  Eigen::MatrixXd r;
  double floor = 0;

  int size() const { return static_cast<int>(scale.size()); }
  // True when r is square, matches scale, and r's diagonal and scale are finite and non-zero.
  bool IsValid() const;
  Eigen::VectorXd ToBeta(const Eigen::VectorXd& gamma) const;
  Eigen::VectorXd ToGamma(const Eigen::VectorXd& beta) const;
  // Replaces each of the rows x N row-major rows j of *block by j S^-1 R^-1 (one dtrsm).
  void WhitenRows(int rows, double* block) const;
  // Raises floor to target (no-op if it is not larger): R becomes the R factor of
  // [R; sqrt(target - floor) I], one O(N^3) LAPACK dtpqrt, no pass over the M x N Jacobian.
  // False (and *this unchanged) if target is not finite, r is not size() x size(), or LAPACK
  // fails.
  //
  // Why: the Jacobian's numerically null directions (singular values below ~1e-11 of its largest
  // after column scaling) carry only rounding noise, which R^-1 amplifies by up to 1e16 at a
  // floor of 1e-32. The whitened Jacobian's spectrum then spreads over [0.2, 2.8] (1000 neurons;
  // more at 3000) and CG needs ~20 (~120) iterations per step. A floor near 1e-22 bounds the
  // amplification by 1e11, leaves the resolved directions at ~1 and the null ones at ~0, and CG
  // converges in ~3 (see README, "Whitened coordinates").
  bool RaiseFloor(double target);
};

// Points per whitened-row chunk: one dtrsm per chunk runs at the speed of one over all points
// (measured at N = 1000 and 3000) while the chunk stays a few MB.
constexpr int kWhitenedChunk = 512;

namespace internal {
// A stamp no other evaluation point of any WhitenedHjb has had (thread-safe).
uint64_t NextWhiteningStamp();
}  // namespace internal

template <int kNumStates, int kNumControls>
class WhitenedHjb : public ceres::EvaluationCallback {
 public:
  // gamma starts at the whitened coordinates of model's beta. set, model and law must outlive
  // this object; model's beta is not changed (see CurrentBeta()). jacobian picks how each
  // point's raw row d res / d beta is made before whitening: the structured formula, or Ceres'
  // autodiff cost function of hjb_residual.h (the design card's Jets).
  WhitenedHjb(const CollocationSet<kNumStates, kNumControls>* set, const ValueModel* model,
              const ControlLaw<kNumControls>* law, Whitening whitening,
              JacobianType jacobian = JacobianType::kStructured)
      : set_(set), model_(model), law_(law), whitening_(std::move(whitening)) {
    CHECK_EQ(whitening_.size(), model_->num_hidden());
    if (jacobian == JacobianType::kAutoDiff) {
      autodiff_.reserve(set_->num_points());
      for (int i = 0; i < set_->num_points(); ++i) {
        autodiff_.emplace_back(MakeAutoDiffHjbCost(set_, model_, law_, i));
      }
    }
    gamma_ = whitening_.ToGamma(model_->beta());
    beta_ = whitening_.ToBeta(gamma_);
    stamp_ = internal::NextWhiteningStamp();
  }

  int num_hidden() const { return model_->num_hidden(); }
  double* gamma() { return gamma_.data(); }
  const Whitening& whitening() const { return whitening_; }
  // beta for the current contents of gamma(): after ceres::Solve, the solution. (The last point
  // Ceres evaluated may have been a rejected trial step.)
  Eigen::VectorXd CurrentBeta() const { return whitening_.ToBeta(gamma_); }

  void PrepareForEvaluation(bool /*evaluate_jacobians*/, bool new_evaluation_point) override {
    if (!new_evaluation_point) return;
    beta_ = whitening_.ToBeta(gamma_);
    stamp_ = internal::NextWhiteningStamp();
  }

  // Point i's weighted residual and, if jacobian is not null, its row d res / d gamma.
  bool Evaluate(int i, double* residual, double* jacobian) const {
    if (!RawPoint(i, residual, nullptr)) return false;
    if (jacobian != nullptr) {
      const double* row = WhitenedRow(i);
      if (row == nullptr) return false;
      std::copy(row, row + num_hidden(), jacobian);
    }
    return true;
  }

 private:
  struct Chunk {
    uint64_t stamp = 0;
    int index = -1;
    bool finite = false;
    std::vector<double> rows;  // row-major, kWhitenedChunk x N
  };

  // The whitened row of point i from this thread's cached chunk; computes the chunk (raw rows,
  // then one triangular solve) when the cache holds another chunk or another evaluation point.
  const double* WhitenedRow(int i) const {
    thread_local Chunk chunk;
    const int n = num_hidden();
    const int index = i / kWhitenedChunk;
    if (chunk.stamp != stamp_ || chunk.index != index) {
      const int first = index * kWhitenedChunk;
      const int rows = std::min(kWhitenedChunk, set_->num_points() - first);
      chunk.rows.resize(static_cast<size_t>(kWhitenedChunk) * n);
      chunk.finite = true;
      double res = 0;
      for (int k = 0; k < rows && chunk.finite; ++k) {
        chunk.finite = RawPoint(first + k, &res, chunk.rows.data() + static_cast<size_t>(k) * n);
      }
      if (chunk.finite) whitening_.WhitenRows(rows, chunk.rows.data());
      chunk.stamp = stamp_;
      chunk.index = index;
    }
    if (!chunk.finite) return nullptr;
    return chunk.rows.data() + static_cast<size_t>(i - index * kWhitenedChunk) * n;
  }

  // Point i's weighted residual and, if row is not null, its raw Jacobian row, at beta_.
  bool RawPoint(int i, double* residual, double* row) const {
    if (autodiff_.empty()) {
      return EvaluateHjbPoint(*set_, *model_, *law_, i, beta_.data(), residual, row);
    }
    const double* parameters[] = {beta_.data()};
    double* jacobians[] = {row};
    return autodiff_[i]->Evaluate(parameters, residual, row != nullptr ? jacobians : nullptr);
  }

  const CollocationSet<kNumStates, kNumControls>* set_;
  const ValueModel* model_;
  const ControlLaw<kNumControls>* law_;
  Whitening whitening_;
  std::vector<std::unique_ptr<ceres::CostFunction>> autodiff_;  // empty: structured rows
  Eigen::VectorXd gamma_;
  Eigen::VectorXd beta_;
  uint64_t stamp_ = 0;
};

// One collocation point's residual block on gamma. Valid only inside a ceres::Problem whose
// evaluation_callback is *whitened (it reads the beta computed there).
template <int kNumStates, int kNumControls>
class WhitenedHjbCostFunction final : public ceres::CostFunction {
 public:
  WhitenedHjbCostFunction(const WhitenedHjb<kNumStates, kNumControls>* whitened, int index)
      : whitened_(whitened), index_(index) {
    set_num_residuals(1);
    mutable_parameter_block_sizes()->push_back(whitened->num_hidden());
  }

  bool Evaluate(double const* const* /*parameters*/, double* residuals,
                double** jacobians) const override {
    double* jacobian = jacobians != nullptr ? jacobians[0] : nullptr;
    return whitened_->Evaluate(index_, residuals, jacobian);
  }

 private:
  const WhitenedHjb<kNumStates, kNumControls>* whitened_;
  int index_;
};

}  // namespace xtfc

#endif  // XTFC_WHITENING_H_
