#include "xtfc/sampling.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <vector>

#include "boost/random/sobol.hpp"
#include "glog/logging.h"

namespace xtfc {
namespace {

// Radical inverse of index in the given base: the Halton coordinate.
double RadicalInverse(uint64_t index, int base) {
  double inverse = 1.0 / base;
  double scale = inverse;
  double value = 0;
  while (index > 0) {
    value += static_cast<double>(index % base) * scale;
    index /= base;
    scale *= inverse;
  }
  return value;
}

int NthPrime(int k) {
  int count = 0;
  for (int candidate = 2;; ++candidate) {
    bool prime = true;
    for (int d = 2; d * d <= candidate; ++d) {
      if (candidate % d == 0) {
        prime = false;
        break;
      }
    }
    if (prime && count++ == k) return candidate;
  }
}

// Rows of unit-cube points mapped onto the box.
void MapToBox(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, PointMatrix* points) {
  for (int i = 0; i < points->rows(); ++i) {
    for (int c = 0; c < points->cols(); ++c) {
      (*points)(i, c) = lower[c] + (upper[c] - lower[c]) * (*points)(i, c);
    }
  }
}

// Cranley-Patterson rotation: a seeded shift modulo 1, one per coordinate.
void Shift(uint64_t seed, PointMatrix* unit) {
  std::mt19937_64 engine(seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (int c = 0; c < unit->cols(); ++c) {
    const double shift = uniform(engine);
    for (int i = 0; i < unit->rows(); ++i) {
      double v = (*unit)(i, c) + shift;
      (*unit)(i, c) = v - std::floor(v);
    }
  }
}

}  // namespace

uint64_t DeriveSeed(uint64_t seed, uint64_t stream) {
  uint64_t z = seed + 0x9e3779b97f4a7c15ULL * (stream + 1);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

PointMatrix SamplePoints(Sampling sampling, const Eigen::VectorXd& lower,
                         const Eigen::VectorXd& upper, int count, uint64_t seed) {
  const int n = static_cast<int>(lower.size());
  CHECK_GT(count, 0);
  CHECK_EQ(upper.size(), n);
  PointMatrix unit;
  switch (sampling) {
    case Sampling::kUniform: {
      unit.resize(count, n);
      std::mt19937_64 engine(seed);
      std::uniform_real_distribution<double> uniform(0.0, 1.0);
      for (int i = 0; i < count; ++i) {
        for (int c = 0; c < n; ++c) unit(i, c) = uniform(engine);
      }
      break;
    }
    case Sampling::kSobol: {
      unit.resize(count, n);
      boost::random::sobol engine(n);
      const double range = static_cast<double>(engine.max() - engine.min()) + 1.0;
      engine.discard(n);  // the first Sobol' point is the cube's corner
      for (int i = 0; i < count; ++i) {
        for (int c = 0; c < n; ++c) unit(i, c) = static_cast<double>(engine() - engine.min()) / range;
      }
      Shift(seed, &unit);
      break;
    }
    case Sampling::kHalton: {
      unit.resize(count, n);
      for (int c = 0; c < n; ++c) {
        const int base = NthPrime(c);
        for (int i = 0; i < count; ++i) unit(i, c) = RadicalInverse(i + 1, base);
      }
      Shift(seed, &unit);
      break;
    }
    case Sampling::kGrid: {
      int k = std::max(1, static_cast<int>(std::floor(std::pow(count, 1.0 / n) + 1e-9)));
      int total = 1;
      for (int c = 0; c < n; ++c) total *= k;
      unit.resize(total, n);
      for (int i = 0; i < total; ++i) {
        int rest = i;
        for (int c = 0; c < n; ++c) {
          unit(i, c) = (rest % k + 0.5) / k;
          rest /= k;
        }
      }
      break;
    }
  }
  MapToBox(lower, upper, &unit);
  return unit;
}

PointMatrix ValidationPoints(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                             uint64_t seed) {
  const int n = static_cast<int>(lower.size());
  if (n >= 3) {
    return SamplePoints(Sampling::kUniform, lower, upper, 20000, DeriveSeed(seed, 1000));
  }
  constexpr int kPerAxis = 101;
  const int total = n == 1 ? kPerAxis : kPerAxis * kPerAxis;
  PointMatrix unit(total, n);
  for (int i = 0; i < total; ++i) {
    int rest = i;
    for (int c = 0; c < n; ++c) {
      unit(i, c) = static_cast<double>(rest % kPerAxis) / (kPerAxis - 1);
      rest /= kPerAxis;
    }
  }
  MapToBox(lower, upper, &unit);
  return unit;
}

namespace {

// How many of count spread points are corners: all 2^n when they fit, else half of count, so
// that a high-dimensional box still gets interior (or face) points.
int NumCorners(int n, int count) {
  if (n < 30 && count >= (1LL << n)) return 1 << n;
  return std::max(1, count / 2);
}

// Writes corners rows of the box's corners: all of them, x1 fastest, when corners = 2^n, else
// distinct corners drawn from seed, so that every coordinate takes both bounds.
void FillCorners(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, int corners,
                 uint64_t seed, PointMatrix* points) {
  const int n = static_cast<int>(lower.size());
  if (n < 30 && corners == (1 << n)) {
    for (int i = 0; i < corners; ++i) {
      for (int c = 0; c < n; ++c) (*points)(i, c) = ((i >> c) & 1) ? upper[c] : lower[c];
    }
    return;
  }
  std::mt19937_64 engine(seed);
  std::bernoulli_distribution coin(0.5);
  std::set<std::vector<bool>> drawn;
  std::vector<bool> corner(n);
  for (int i = 0; i < corners;) {
    for (int c = 0; c < n; ++c) corner[c] = coin(engine);
    if (!drawn.insert(corner).second) continue;
    for (int c = 0; c < n; ++c) (*points)(i, c) = corner[c] ? upper[c] : lower[c];
    ++i;
  }
}

}  // namespace

PointMatrix SpreadPoints(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, int count,
                         uint64_t seed) {
  const int n = static_cast<int>(lower.size());
  CHECK_GT(count, 0);
  CHECK_EQ(upper.size(), n);
  const int corners = NumCorners(n, count);
  PointMatrix points(count, n);
  FillCorners(lower, upper, corners, DeriveSeed(seed, 1), &points);
  if (count > corners) {
    points.bottomRows(count - corners) =
        SamplePoints(Sampling::kHalton, lower, upper, count - corners, seed);
  }
  return points;
}

PointMatrix BoundaryPoints(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, int count,
                           uint64_t seed) {
  const int n = static_cast<int>(lower.size());
  PointMatrix points = SpreadPoints(lower, upper, count, seed);
  const int corners = NumCorners(n, count);
  // Past the corners, each Halton point moves to a face: coordinate k % n to its lower bound on
  // even k, its upper bound on odd k, so every face gets its share.
  for (int i = corners; i < count; ++i) {
    const int k = i - corners;
    const int c = k % n;
    points(i, c) = (k / n) % 2 == 0 ? lower[c] : upper[c];
  }
  return points;
}

}  // namespace xtfc
