#include "core/occupancy/grid_spec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>

namespace foresight::occupancy {
namespace {

GridSpec SmallGrid() {
  GridSpec grid;
  // Binary fractions, so that the far faces are exact (the far-face check needs that).
  grid.origin = Eigen::Vector3d(-0.375, 0.25, -1.0);
  grid.dims = Eigen::Vector3i(7, 5, 3);
  grid.voxel_size = 0.125;
  return grid;
}

TEST(GridSpec, CenterAndIndexOfRoundTripForEveryVoxel) {
  const GridSpec grid = SmallGrid();
  ASSERT_EQ(grid.size(), 105);
  for (int64_t index = 0; index < grid.size(); ++index) {
    const Eigen::Vector3d c = grid.Center(index);
    EXPECT_EQ(grid.IndexOf(c), index);
    // The centre is strictly inside the grid, half a voxel from the nearest faces at most.
    EXPECT_TRUE((c.array() > grid.origin.array()).all());
    EXPECT_TRUE((c.array() < grid.max_corner().array()).all());
  }
}

TEST(GridSpec, IndexFollowsTheDocumentedLayout) {
  const GridSpec grid = SmallGrid();
  const double s = grid.voxel_size;
  // Voxel (i, j, k) = (2, 3, 1) -> 2 + 7 * (3 + 5 * 1) = 58.
  const Eigen::Vector3d p = grid.origin + s * Eigen::Vector3d(2.3, 3.9, 1.01);
  EXPECT_EQ(grid.IndexOf(p), 58);
  EXPECT_EQ(grid.IndexOf(grid.origin), 0);
  EXPECT_NEAR((grid.Center(58) - (grid.origin + s * Eigen::Vector3d(2.5, 3.5, 1.5))).norm(), 0.0,
              1e-12);
}

TEST(GridSpec, RandomPointsLandInTheVoxelThatHoldsThem) {
  const GridSpec grid = SmallGrid();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int n = 0; n < 2000; ++n) {
    const Eigen::Vector3d f(u(rng), u(rng), u(rng));
    const Eigen::Vector3d p =
        grid.origin + grid.voxel_size * grid.dims.cast<double>().cwiseProduct(f);
    const int64_t index = grid.IndexOf(p);
    ASSERT_GE(index, 0);
    const Eigen::Vector3d d = (p - grid.Center(index)).cwiseAbs();
    EXPECT_LE(d.maxCoeff(), 0.5 * grid.voxel_size + 1e-12);
  }
}

TEST(GridSpec, OutsideNonFiniteAndHugePointsGiveMinusOne) {
  const GridSpec grid = SmallGrid();
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Eigen::Vector3d inside = grid.Center(10);
  for (int d = 0; d < 3; ++d) {
    Eigen::Vector3d p = inside;
    p(d) = grid.origin(d) - 1e-9;
    EXPECT_EQ(grid.IndexOf(p), -1) << "below face " << d;
    p(d) = grid.max_corner()(d);  // the far faces are excluded
    EXPECT_EQ(grid.IndexOf(p), -1) << "on far face " << d;
    p(d) = grid.max_corner()(d) + 0.5;
    EXPECT_EQ(grid.IndexOf(p), -1) << "above face " << d;
    for (const double bad : {nan, inf, -inf, 1e300, -1e300}) {
      p(d) = bad;
      EXPECT_EQ(grid.IndexOf(p), -1) << "coordinate " << d << " = " << bad;
    }
  }
}

TEST(GridSpec, DefaultGridIsValid) {
  const GridSpec grid;
  EXPECT_NO_THROW(grid.Validate());
  EXPECT_EQ(grid.size(), 64000);
}

TEST(GridSpec, ValidateRejectsBadGrids) {
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const double size : {0.0, -0.05, nan, inf}) {
    GridSpec grid;
    grid.voxel_size = size;
    EXPECT_THROW(grid.Validate(), std::invalid_argument) << "voxel_size " << size;
  }
  for (int d = 0; d < 3; ++d) {
    GridSpec grid;
    grid.origin(d) = nan;
    EXPECT_THROW(grid.Validate(), std::invalid_argument);
    grid.origin(d) = inf;
    EXPECT_THROW(grid.Validate(), std::invalid_argument);
    GridSpec flat;
    flat.dims(d) = 0;
    EXPECT_THROW(flat.Validate(), std::invalid_argument);
    flat.dims(d) = -3;
    EXPECT_THROW(flat.Validate(), std::invalid_argument);
  }
  GridSpec huge;
  huge.dims = Eigen::Vector3i(1291, 1291, 1291);  // 2.15e9 > 2^31 voxels
  EXPECT_THROW(huge.Validate(), std::invalid_argument);
  huge.dims = Eigen::Vector3i(1290, 1290, 1290);  // 2.1467e9 <= 2^31
  EXPECT_NO_THROW(huge.Validate());
  GridSpec overflowing;  // finite size, but the far corner overflows
  overflowing.voxel_size = 1e308;
  EXPECT_THROW(overflowing.Validate(), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::occupancy
