#include "xtfc/sampling.h"

#include <set>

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

TEST(Sampling, Strings) {
  Sampling s;
  EXPECT_TRUE(StringToSampling("Sobol", &s));
  EXPECT_EQ(s, Sampling::kSobol);
  EXPECT_FALSE(StringToSampling("latin", &s));
}

}  // namespace
}  // namespace xtfc
