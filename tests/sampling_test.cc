#include "xtfc/sampling.h"

#include <set>
#include <vector>

#include "gtest/gtest.h"

namespace xtfc {
namespace {

const Eigen::Vector3d kLower(-1.0, -2.0, 0.0);
const Eigen::Vector3d kUpper(1.0, 2.0, 0.5);

TEST(Sampling, EverySchemeStaysInTheBoxAndIsSeeded) {
  for (Sampling s : {Sampling::kUniform, Sampling::kSobol, Sampling::kHalton}) {
    const PointMatrix a = SamplePoints(s, kLower, kUpper, 500, 11);
    const PointMatrix b = SamplePoints(s, kLower, kUpper, 500, 11);
    const PointMatrix c = SamplePoints(s, kLower, kUpper, 500, 12);
    ASSERT_EQ(a.rows(), 500);
    ASSERT_EQ(a.cols(), 3);
    EXPECT_EQ(a, b) << SamplingToString(s);
    EXPECT_NE(a, c) << SamplingToString(s);
    for (int i = 0; i < a.rows(); ++i) {
      for (int d = 0; d < 3; ++d) {
        EXPECT_GE(a(i, d), kLower[d]);
        EXPECT_LE(a(i, d), kUpper[d]);
      }
    }
  }
}

// Low-discrepancy sets fill the box evenly: each of the 8 octants of 512 points holds 64 +- a
// few (a uniform draw would scatter by +- 8, one standard deviation).
TEST(Sampling, QuasiRandomFillsOctantsEvenly) {
  for (Sampling s : {Sampling::kSobol, Sampling::kHalton}) {
    const PointMatrix p = SamplePoints(s, -Eigen::Vector3d::Ones(), Eigen::Vector3d::Ones(), 512, 3);
    int count[8] = {};
    for (int i = 0; i < p.rows(); ++i) {
      count[(p(i, 0) > 0) + 2 * (p(i, 1) > 0) + 4 * (p(i, 2) > 0)]++;
    }
    for (int k = 0; k < 8; ++k) EXPECT_NEAR(count[k], 64, 6) << SamplingToString(s) << k;
  }
}

TEST(Sampling, GridIsCellCentred) {
  const PointMatrix p = SamplePoints(Sampling::kGrid, Eigen::Vector2d(-1, -1),
                                     Eigen::Vector2d(1, 1), 17, 0);
  ASSERT_EQ(p.rows(), 16);  // 4 x 4 <= 17
  std::set<double> xs;
  for (int i = 0; i < p.rows(); ++i) xs.insert(p(i, 0));
  EXPECT_EQ(xs, (std::set<double>{-0.75, -0.25, 0.25, 0.75}));
}

TEST(Sampling, ValidationPoints) {
  const PointMatrix grid = ValidationPoints(Eigen::Vector2d(-1, -2), Eigen::Vector2d(1, 2), 5);
  ASSERT_EQ(grid.rows(), 101 * 101);
  EXPECT_EQ(grid(0, 0), -1.0);
  EXPECT_EQ(grid(100, 0), 1.0);
  EXPECT_EQ(grid(grid.rows() - 1, 1), 2.0);
  const PointMatrix cloud = ValidationPoints(kLower, kUpper, 5);
  EXPECT_EQ(cloud.rows(), 20000);
  // Its own stream: not the training draw with the same seed.
  EXPECT_NE(cloud.topRows(10), SamplePoints(Sampling::kUniform, kLower, kUpper, 10, 5));
}

// All 2^n corners first (x1 fastest) where they fit in count; in a box with more corners than
// that, half of count as distinct drawn corners, every coordinate at both bounds, then points
// strictly inside (SpreadPoints) or on a face (BoundaryPoints).
TEST(Sampling, SpreadAndBoundaryPointsReachCornersInAnyDimension) {
  const PointMatrix small = SpreadPoints(kLower, kUpper, 44, 3);
  for (int i = 0; i < 8; ++i) {
    for (int c = 0; c < 3; ++c) EXPECT_EQ(small(i, c), ((i >> c) & 1) ? kUpper[c] : kLower[c]);
  }
  for (int i = 8; i < 44; ++i) {
    for (int c = 0; c < 3; ++c) {
      EXPECT_GT(small(i, c), kLower[c]);
      EXPECT_LT(small(i, c), kUpper[c]);
    }
  }
  for (int n : {6, 10, 40}) {
    const Eigen::VectorXd lower = -Eigen::VectorXd::Ones(n), upper = 2 * Eigen::VectorXd::Ones(n);
    const PointMatrix spread = SpreadPoints(lower, upper, 44, 5);
    std::set<std::vector<double>> corners;
    Eigen::VectorXi at_upper = Eigen::VectorXi::Zero(n);
    for (int i = 0; i < 22; ++i) {
      std::vector<double> row(n);
      for (int c = 0; c < n; ++c) {
        row[c] = spread(i, c);
        EXPECT_TRUE(row[c] == lower[c] || row[c] == upper[c]) << n << " " << i;
        at_upper[c] += row[c] == upper[c];
      }
      corners.insert(row);
    }
    EXPECT_EQ(corners.size(), 22u) << n;
    EXPECT_GT(at_upper.minCoeff(), 0) << n;
    EXPECT_LT(at_upper.maxCoeff(), 22) << n;
    for (int i = 22; i < 44; ++i) {
      EXPECT_GT((spread.row(i).transpose() - lower).minCoeff(), 0) << n << " " << i;
      EXPECT_GT((upper - spread.row(i).transpose()).minCoeff(), 0) << n << " " << i;
    }
    EXPECT_EQ(SpreadPoints(lower, upper, 44, 5), spread) << n;
    EXPECT_NE(SpreadPoints(lower, upper, 44, 6), spread) << n;
    const PointMatrix boundary = BoundaryPoints(lower, upper, 44, 5);
    EXPECT_EQ(boundary.topRows(22), spread.topRows(22)) << n;
    for (int i = 22; i < 44; ++i) {
      const int on_face = ((boundary.row(i).transpose() - lower).array() == 0).count() +
                          ((upper - boundary.row(i).transpose()).array() == 0).count();
      EXPECT_EQ(on_face, 1) << n << " " << i;
    }
  }
}

TEST(Sampling, Strings) {
  Sampling s;
  EXPECT_TRUE(StringToSampling("Sobol", &s));
  EXPECT_EQ(s, Sampling::kSobol);
  EXPECT_FALSE(StringToSampling("latin", &s));
}

}  // namespace
}  // namespace xtfc
