// Collocation and validation points in the training box.
//
//   kUniform  i.i.d. uniform draws from the seed
//   kSobol    Sobol' sequence (Boost.Random), randomly shifted modulo 1 by a seeded offset
//             (Cranley-Patterson rotation), so different seeds give different point sets
//   kHalton   Halton sequence (radical inverses in the first n primes), shifted the same way
//   kGrid     a tensor grid of cell centres, k per axis with k^n <= count as close as possible;
//             cell centres never touch the boundary, where the validation grid has points
//
//   xtfc::PointMatrix x = xtfc::SamplePoints(xtfc::Sampling::kHalton, lower, upper, 800, seed);
//   // x.row(i) is one state; rows are contiguous.

#ifndef XTFC_SAMPLING_H_
#define XTFC_SAMPLING_H_

#include <cstdint>
#include <string>

#include "Eigen/Core"

namespace xtfc {

using PointMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

enum class Sampling {
  kUniform,
  kSobol,
  kHalton,
  kGrid,
};

// "uniform", "sobol", "halton" or "grid" (case-insensitive).
bool StringToSampling(std::string value, Sampling* sampling);
const char* SamplingToString(Sampling sampling);

// count points in the box [lower, upper] (count >= 1; for kGrid the result has k^n rows).
PointMatrix SamplePoints(Sampling sampling, const Eigen::VectorXd& lower,
                         const Eigen::VectorXd& upper, int count, uint64_t seed);

// The validation set, never used for training: for n <= 2 a 101-per-axis grid over the closed
// box (boundary included); for n >= 3, 20000 uniform points from a stream of their own.
PointMatrix ValidationPoints(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                             uint64_t seed);

// count points spread over the whole closed box, its corners first: the box's 2^n corners when
// count >= 2^n, else count / 2 distinct corners drawn from seed (every coordinate at both bounds,
// and interior points left in a high-dimensional box), then shifted Halton points from seed. For
// checks that must reach the box's extremes, such as verification starts.
PointMatrix SpreadPoints(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, int count,
                         uint64_t seed);

// count points on the box's boundary: its corners first (as SpreadPoints), then shifted Halton
// points each moved onto a face, the faces taken in turn.
PointMatrix BoundaryPoints(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, int count,
                           uint64_t seed);

// Distinct, well-mixed 64-bit seeds from one user seed (SplitMix64), so the weight draw, the
// collocation points and the validation points never share a random stream.
uint64_t DeriveSeed(uint64_t seed, uint64_t stream);

}  // namespace xtfc

#endif  // XTFC_SAMPLING_H_
