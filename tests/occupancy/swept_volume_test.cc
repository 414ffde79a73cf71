#include "core/occupancy/swept_volume.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "core/motion/human_model.h"
#include "tests/occupancy/test_motions.h"

namespace foresight::occupancy {
namespace {

using testing::LinearPath;
using testing::ReachPose;
using testing::RestPose;

constexpr double kStep = 0.02;  // the authors' surface step

double DistanceToSegment(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                         const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  double t = len2 > 0.0 ? (p - a).dot(ab) / len2 : 0.0;
  t = std::min(1.0, std::max(0.0, t));
  return (a + t * ab - p).norm();
}

// Calls f(index, centre) for every voxel of the grid whose centre lies in the box [lo, hi].
template <typename F>
void ForVoxelsInBox(const GridSpec& grid, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi,
                    const F& f) {
  Eigen::Vector3i first;
  Eigen::Vector3i last;
  for (int d = 0; d < 3; ++d) {
    first(d) =
        std::max(0, static_cast<int>(std::floor((lo(d) - grid.origin(d)) / grid.voxel_size)));
    last(d) = std::min(grid.dims(d) - 1,
                       static_cast<int>(std::floor((hi(d) - grid.origin(d)) / grid.voxel_size)));
  }
  for (int k = first.z(); k <= last.z(); ++k) {
    for (int j = first.y(); j <= last.y(); ++j) {
      for (int i = first.x(); i <= last.x(); ++i) {
        const int64_t index = i + int64_t{grid.dims.x()} * (j + int64_t{grid.dims.y()} * k);
        f(index, grid.Center(index));
      }
    }
  }
}

// Brute-force reference on fine sub-steps of the path (linear in joint space, as the
// implementation interpolates), independent of the implementation's sampling.
struct Reference {
  // Centre inside some capsule at one sub-step and outside that capsule at another: that
  // capsule's surface passed through the voxel centre in between.
  std::vector<int64_t> crossed;
  // Voxel entirely inside some capsule at some sub-step.
  std::vector<int64_t> fully_inside;
  // Largest surface-point move between consecutive sub-steps, m.
  double max_substep_move = 0.0;
};

Reference BruteForce(const motion::HumanModel& model, const Eigen::MatrixXd& path,
                     const GridSpec& grid, int substeps_per_segment) {
  const size_t num_capsules = motion::HumanModel::CapsuleNames().size();
  const size_t n = static_cast<size_t>(grid.size());
  std::vector<int> inside_count(num_capsules * n, 0);
  std::vector<uint8_t> fully_inside(n, 0);
  const double half_diagonal = 0.5 * std::sqrt(3.0) * grid.voxel_size;
  Reference ref;
  int total = 0;
  Eigen::Matrix3Xd previous;
  const int segments = static_cast<int>(path.cols()) - 1;
  for (int seg = 0; seg < std::max(segments, 1); ++seg) {
    for (int k = seg == 0 ? 0 : 1; k <= substeps_per_segment; ++k) {
      const double s = static_cast<double>(k) / substeps_per_segment;
      const Eigen::VectorXd q =
          segments == 0 ? Eigen::VectorXd(path.col(0))
                        : Eigen::VectorXd((1.0 - s) * path.col(seg) + s * path.col(seg + 1));
      ++total;
      const Eigen::Matrix3Xd points = model.SurfacePoints(q, kStep);
      if (previous.cols() == points.cols()) {
        ref.max_substep_move =
            std::max(ref.max_substep_move, (points - previous).colwise().norm().maxCoeff());
      }
      previous = points;
      const std::vector<motion::Capsule> capsules = model.Capsules(q);
      for (size_t c = 0; c < capsules.size(); ++c) {
        const motion::Capsule& cap = capsules[c];
        const Eigen::Vector3d r = Eigen::Vector3d::Constant(cap.radius);
        ForVoxelsInBox(grid, cap.a.cwiseMin(cap.b) - r, cap.a.cwiseMax(cap.b) + r,
                       [&](int64_t index, const Eigen::Vector3d& centre) {
                         const double d = DistanceToSegment(centre, cap.a, cap.b);
                         if (d <= cap.radius) ++inside_count[c * n + static_cast<size_t>(index)];
                         if (d <= cap.radius - half_diagonal) {
                           fully_inside[static_cast<size_t>(index)] = 1;
                         }
                       });
      }
    }
  }
  for (size_t index = 0; index < n; ++index) {
    bool crossed = false;
    for (size_t c = 0; c < num_capsules; ++c) {
      const int count = inside_count[c * n + index];
      crossed = crossed || (count > 0 && count < total);
    }
    if (crossed) ref.crossed.push_back(static_cast<int64_t>(index));
    if (fully_inside[index]) ref.fully_inside.push_back(static_cast<int64_t>(index));
  }
  return ref;
}

std::vector<int64_t> Missing(const std::vector<int64_t>& wanted, const SweptVolume& volume) {
  std::vector<int64_t> missing;
  for (const int64_t index : wanted) {
    if (!volume.Contains(index)) missing.push_back(index);
  }
  return missing;
}

// A short reach given by only three postures, so the implementation must subdivide.
Eigen::MatrixXd ShortReach() { return LinearPath(RestPose(), ReachPose(), 3); }

TEST(SweptVolume, ConstructorKeepsSortedIndicesAndAnswersMembership) {
  const GridSpec grid;
  const std::vector<int64_t> indices = {0, 5, 63, 64, 65, 1000, grid.size() - 1};
  const SweptVolume v(grid, indices);
  EXPECT_EQ(v.indices(), indices);
  EXPECT_EQ(v.size(), 7);
  EXPECT_FALSE(v.empty());
  EXPECT_NEAR(v.volume(), 7 * 0.05 * 0.05 * 0.05, 1e-15);
  int64_t members = 0;
  for (int64_t i = 0; i < grid.size(); ++i) members += v.Contains(i) ? 1 : 0;
  EXPECT_EQ(members, 7);
  for (const int64_t i : indices) {
    EXPECT_TRUE(v.Contains(i));
    EXPECT_TRUE(v.Contains(grid.Center(i)));
  }
  EXPECT_FALSE(v.Contains(int64_t{-1}));
  EXPECT_FALSE(v.Contains(grid.size()));
  EXPECT_FALSE(v.Contains(Eigen::Vector3d(100.0, 0.0, 0.0)));
  EXPECT_FALSE(v.Contains(Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN())));

  const SweptVolume empty(grid);
  EXPECT_TRUE(empty.empty());
  EXPECT_FALSE(empty.Contains(int64_t{0}));
  EXPECT_NE(empty, v);
  EXPECT_EQ(SweptVolume(grid, indices), v);
}

TEST(SweptVolume, ConstructorRejectsUnsortedRepeatedOrOutOfRangeIndices) {
  const GridSpec grid;
  EXPECT_THROW(SweptVolume(grid, {3, 2}), std::invalid_argument);
  EXPECT_THROW(SweptVolume(grid, {2, 2}), std::invalid_argument);
  EXPECT_THROW(SweptVolume(grid, {-1, 2}), std::invalid_argument);
  EXPECT_THROW(SweptVolume(grid, {2, grid.size()}), std::invalid_argument);
  GridSpec bad;
  bad.voxel_size = -1.0;
  EXPECT_THROW(SweptVolume(bad, {1}), std::invalid_argument);
  EXPECT_THROW(SweptVolume{bad}, std::invalid_argument);
}

TEST(ComputeSweptVolume, ContainsTheVoxelOfEverySurfacePointOfEveryPosture) {
  const motion::HumanModel model;
  const GridSpec grid;
  const Eigen::MatrixXd path = LinearPath(RestPose(), ReachPose(), 12);
  const SweptVolume v = ComputeSweptVolume(model, path, grid);
  ASSERT_GT(v.size(), 500);
  int64_t inside_grid = 0;
  for (int c = 0; c < path.cols(); ++c) {
    const Eigen::Matrix3Xd points = model.SurfacePoints(path.col(c), kStep);
    for (int p = 0; p < points.cols(); ++p) {
      const int64_t index = grid.IndexOf(points.col(p));
      if (index < 0) continue;
      ++inside_grid;
      ASSERT_TRUE(v.Contains(index)) << "posture " << c << " point " << p;
    }
  }
  EXPECT_GT(inside_grid, 1000);  // the body is in the grid, so the check above has teeth
}

TEST(ComputeSweptVolume, SkipsNoVoxelTheBodySurfaceSweepsThrough) {
  const motion::HumanModel model;
  const GridSpec grid;
  const Eigen::MatrixXd path = ShortReach();
  const Reference ref = BruteForce(model, path, grid, 400);
  ASSERT_LT(ref.max_substep_move, 0.005);  // the reference itself is fine enough
  ASSERT_GT(ref.crossed.size(), 300u);
  const SweptVolume v = ComputeSweptVolume(model, path, grid);
  const std::vector<int64_t> missing = Missing(ref.crossed, v);
  EXPECT_TRUE(missing.empty()) << missing.size() << " of " << ref.crossed.size()
                               << " swept voxels missing, first " << missing.front();

  // And nothing spurious: every member is within reach of a capsule surface at some sub-step.
  const double reach = 0.5 * std::sqrt(3.0) * grid.voxel_size + ref.max_substep_move + 1e-9;
  std::vector<uint8_t> near_surface(static_cast<size_t>(grid.size()), 0);
  for (int k = 0; k <= 800; ++k) {
    const double s = k / 400.0;
    const int seg = std::min(1, k / 400);
    const double t = s - seg;
    const Eigen::VectorXd q = (1.0 - t) * path.col(seg) + t * path.col(seg + 1);
    for (const motion::Capsule& cap : model.Capsules(q)) {
      const Eigen::Vector3d r = Eigen::Vector3d::Constant(cap.radius + reach);
      ForVoxelsInBox(grid, cap.a.cwiseMin(cap.b) - r, cap.a.cwiseMax(cap.b) + r,
                     [&](int64_t index, const Eigen::Vector3d& centre) {
                       const double d = DistanceToSegment(centre, cap.a, cap.b);
                       if (std::abs(d - cap.radius) <= reach) {
                         near_surface[static_cast<size_t>(index)] = 1;
                       }
                     });
    }
  }
  for (const int64_t index : v.indices()) {
    ASSERT_TRUE(near_surface[static_cast<size_t>(index)]) << "voxel " << index;
  }
}

TEST(ComputeSweptVolume, CoarseSamplingWouldSkipVoxels) {
  // The same check against the reference, with subdivision effectively off: it must find gaps,
  // otherwise the test above proves nothing.
  const motion::HumanModel model;
  const GridSpec grid;
  const Eigen::MatrixXd path = ShortReach();
  const Reference ref = BruteForce(model, path, grid, 400);
  SweptVolumeParams coarse;
  coarse.max_point_displacement = 10.0;
  const SweptVolume v = ComputeSweptVolume(model, path, grid, coarse);
  EXPECT_GT(Missing(ref.crossed, v).size(), 50u);
}

TEST(ComputeSweptVolume, FilledVolumeHoldsEveryVoxelFullyInsideTheBody) {
  const motion::HumanModel model;
  const GridSpec grid;
  const Eigen::MatrixXd path = ShortReach();
  const Reference ref = BruteForce(model, path, grid, 400);
  ASSERT_GT(ref.fully_inside.size(), 100u);
  SweptVolumeParams params;
  params.fill_interior = true;
  const SweptVolume filled = ComputeSweptVolume(model, path, grid, params);
  const std::vector<int64_t> missing = Missing(ref.fully_inside, filled);
  EXPECT_TRUE(missing.empty()) << missing.size() << " of " << ref.fully_inside.size()
                               << " interior voxels missing";
  // Filling only adds voxels.
  const SweptVolume shell = ComputeSweptVolume(model, path, grid);
  EXPECT_TRUE(Missing(shell.indices(), filled).empty());
  EXPECT_GT(filled.size(), shell.size());
}

TEST(ComputeSweptVolume, DenseAndSparsePathsOfTheSameMotionAgreeClosely) {
  // The same straight joint-space motion given by 3 or by 60 postures: both are refined to the
  // same displacement bound, so they differ only in voxels the surface merely grazes.
  const motion::HumanModel model;
  const GridSpec grid;
  const SweptVolume sparse = ComputeSweptVolume(model, ShortReach(), grid);
  const SweptVolume dense =
      ComputeSweptVolume(model, LinearPath(RestPose(), ReachPose(), 60), grid);
  const size_t only_sparse = Missing(sparse.indices(), dense).size();
  const size_t only_dense = Missing(dense.indices(), sparse).size();
  EXPECT_LT(static_cast<double>(only_sparse + only_dense), 0.02 * dense.size());
}

TEST(ComputeSweptVolume, StationaryBodyEqualsItsCurrentOccupancy) {
  const motion::HumanModel model;
  const GridSpec grid;
  for (const Eigen::VectorXd& q : {RestPose(), ReachPose()}) {
    const SweptVolume now = CurrentOccupancy(model, q, grid);
    ASSERT_GT(now.size(), 200);
    EXPECT_EQ(ComputeSweptVolume(model, LinearPath(q, q, 5), grid), now);
    EXPECT_EQ(ComputeSweptVolume(model, LinearPath(q, q, 1), grid), now);
  }
}

TEST(ComputeSweptVolume, FullTurnBetweenTwoPosturesIsNotMistakenForStandingStill) {
  // The pelvis yaw goes round by 2 pi between two postures: both ends are the same pose, but the
  // body swings through the pose turned by pi on the way.
  const motion::HumanModel model;
  const GridSpec grid;
  Eigen::VectorXd start = RestPose();
  start(static_cast<int>(motion::HumanDof::kPelvisTransX)) = 0.0;
  start(static_cast<int>(motion::HumanDof::kPelvisTransY)) = -1.5;
  Eigen::VectorXd end = start;
  end(static_cast<int>(motion::HumanDof::kPelvisRotZ)) += 2.0 * M_PI;
  Eigen::VectorXd half = start;
  half(static_cast<int>(motion::HumanDof::kPelvisRotZ)) += M_PI;
  const SweptVolume turn = ComputeSweptVolume(model, LinearPath(start, end, 2), grid);
  const SweptVolume at_half = CurrentOccupancy(model, half, grid);
  EXPECT_TRUE(Missing(at_half.indices(), turn).empty());
  EXPECT_GT(turn.size(), CurrentOccupancy(model, start, grid).size() * 2);
}

TEST(ComputeSweptVolume, BodyOutsideTheGridGivesAnEmptyVolume) {
  const motion::HumanModel model;
  const GridSpec grid;
  Eigen::VectorXd far = RestPose();
  far(0) = 50.0;
  EXPECT_TRUE(ComputeSweptVolume(model, LinearPath(far, far, 3), grid).empty());
}

TEST(ComputeSweptVolume, RejectsBadPathsGridsAndParams) {
  const motion::HumanModel model;
  const GridSpec grid;
  const Eigen::MatrixXd good = ShortReach();
  EXPECT_THROW((void)ComputeSweptVolume(model, Eigen::MatrixXd::Zero(11, 3), grid),
               std::invalid_argument);
  EXPECT_THROW((void)ComputeSweptVolume(model, Eigen::MatrixXd::Zero(13, 3), grid),
               std::invalid_argument);
  EXPECT_THROW((void)ComputeSweptVolume(model, Eigen::MatrixXd::Zero(12, 0), grid),
               std::invalid_argument);
  for (const double bad :
       {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    Eigen::MatrixXd path = good;
    path(7, 1) = bad;
    EXPECT_THROW((void)ComputeSweptVolume(model, path, grid), std::invalid_argument);
  }
  GridSpec bad_grid;
  bad_grid.dims.y() = 0;
  EXPECT_THROW((void)ComputeSweptVolume(model, good, bad_grid), std::invalid_argument);
  const auto rejects = [&](const SweptVolumeParams& params) {
    EXPECT_THROW((void)ComputeSweptVolume(model, good, grid, params), std::invalid_argument);
  };
  SweptVolumeParams p;
  p.surface_step = 0.0;
  rejects(p);
  p.surface_step = std::numeric_limits<double>::quiet_NaN();
  rejects(p);
  p = {};
  p.max_point_displacement = -0.01;
  rejects(p);
  p.max_point_displacement = std::numeric_limits<double>::infinity();
  rejects(p);
  p = {};
  p.max_samples = 0;
  rejects(p);
}

TEST(ComputeSweptVolume, RejectsAPathThatJumpsTooFarForTheSampleBudget) {
  const motion::HumanModel model;
  const GridSpec grid;
  Eigen::VectorXd a = RestPose();
  Eigen::VectorXd b = a;
  b(1) += 100.0;  // a 100 m jump needs ~4000 postures at 0.025 m
  SweptVolumeParams params;
  params.max_samples = 1000;
  EXPECT_THROW((void)ComputeSweptVolume(model, LinearPath(a, b, 2), grid, params),
               std::invalid_argument);
  b = a;
  b(static_cast<int>(motion::HumanDof::kPelvisRotZ)) = 1e12;  // a wild turn, not an int overflow
  EXPECT_THROW((void)ComputeSweptVolume(model, LinearPath(a, b, 2), grid, params),
               std::invalid_argument);
}

TEST(CurrentOccupancy, DilationAddsExactlyTheVoxelsNearTheSurface) {
  const motion::HumanModel model;
  const GridSpec grid;
  const Eigen::VectorXd q = ReachPose();
  CurrentOccupancyParams params;
  params.dilation_radius = 0.08;
  const SweptVolume dilated = CurrentOccupancy(model, q, grid, params);
  const SweptVolume plain = CurrentOccupancy(model, q, grid);
  const Eigen::Matrix3Xd points = model.SurfacePoints(q, kStep);
  std::vector<uint8_t> expected(static_cast<size_t>(grid.size()), 0);
  for (const int64_t index : plain.indices()) expected[static_cast<size_t>(index)] = 1;
  for (int p = 0; p < points.cols(); ++p) {
    const Eigen::Vector3d point = points.col(p);
    const Eigen::Vector3d r = Eigen::Vector3d::Constant(params.dilation_radius + 0.05);
    ForVoxelsInBox(grid, point - r, point + r, [&](int64_t index, const Eigen::Vector3d& centre) {
      if ((centre - point).norm() <= params.dilation_radius) {
        expected[static_cast<size_t>(index)] = 1;
      }
    });
  }
  std::vector<int64_t> expected_indices;
  for (size_t i = 0; i < expected.size(); ++i) {
    if (expected[i]) expected_indices.push_back(static_cast<int64_t>(i));
  }
  EXPECT_EQ(dilated.indices(), expected_indices);
  EXPECT_GT(dilated.size(), plain.size() * 2);
}

TEST(CurrentOccupancy, FillInteriorAddsExactlyTheVoxelsCentredInsideACapsule) {
  const motion::HumanModel model;
  const GridSpec grid;
  const Eigen::VectorXd q = RestPose();
  CurrentOccupancyParams params;
  params.fill_interior = true;
  const SweptVolume filled = CurrentOccupancy(model, q, grid, params);
  const SweptVolume plain = CurrentOccupancy(model, q, grid);
  std::vector<uint8_t> expected(static_cast<size_t>(grid.size()), 0);
  for (const int64_t index : plain.indices()) expected[static_cast<size_t>(index)] = 1;
  for (const motion::Capsule& cap : model.Capsules(q)) {
    const Eigen::Vector3d r = Eigen::Vector3d::Constant(cap.radius + 0.05);
    ForVoxelsInBox(grid, cap.a.cwiseMin(cap.b) - r, cap.a.cwiseMax(cap.b) + r,
                   [&](int64_t index, const Eigen::Vector3d& centre) {
                     if (DistanceToSegment(centre, cap.a, cap.b) <= cap.radius) {
                       expected[static_cast<size_t>(index)] = 1;
                     }
                   });
  }
  int64_t count = 0;
  for (size_t i = 0; i < expected.size(); ++i) {
    count += expected[i];
    EXPECT_EQ(filled.Contains(static_cast<int64_t>(i)), expected[i] == 1) << "voxel " << i;
  }
  EXPECT_EQ(filled.size(), count);
  EXPECT_GT(filled.size(), plain.size());
}

TEST(CurrentOccupancy, RejectsBadInput) {
  const motion::HumanModel model;
  const GridSpec grid;
  EXPECT_THROW((void)CurrentOccupancy(model, Eigen::VectorXd::Zero(11), grid),
               std::invalid_argument);
  Eigen::VectorXd q = RestPose();
  q(3) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW((void)CurrentOccupancy(model, q, grid), std::invalid_argument);
  CurrentOccupancyParams params;
  params.dilation_radius = -0.1;
  EXPECT_THROW((void)CurrentOccupancy(model, RestPose(), grid, params), std::invalid_argument);
  params = {};
  params.surface_step = -1.0;
  EXPECT_THROW((void)CurrentOccupancy(model, RestPose(), grid, params), std::invalid_argument);
  GridSpec bad_grid;
  bad_grid.voxel_size = 0.0;
  EXPECT_THROW((void)CurrentOccupancy(model, RestPose(), bad_grid), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::occupancy
