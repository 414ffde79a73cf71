#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <octomap/ColorOcTree.h>
#include <octomap/OcTree.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "core/planning/fcl_distance.h"
#include "core/planning/geometry.h"
#include "core/planning/signed_distance_field.h"
#include "tests/testing/temp_dir.h"

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;

Primitive Box(const Eigen::Vector3d& centre, const Eigen::Vector3d& size, double yaw = 0.0) {
  Primitive p;
  p.name = "box";
  p.type = ShapeType::kBox;
  p.X_WS.translation() = centre;
  p.X_WS.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  p.size = size;
  return p;
}

Primitive Cylinder(const Eigen::Vector3d& centre, double radius, double length,
                   const Eigen::Matrix3d& R = Eigen::Matrix3d::Identity()) {
  Primitive p;
  p.name = "cylinder";
  p.type = ShapeType::kCylinder;
  p.X_WS.translation() = centre;
  p.X_WS.linear() = R;
  p.radius = radius;
  p.length = length;
  return p;
}

Primitive Sphere(const Eigen::Vector3d& centre, double radius) {
  Primitive p;
  p.name = "sphere";
  p.type = ShapeType::kSphere;
  p.X_WS.translation() = centre;
  p.radius = radius;
  return p;
}

TEST(GeometryTest, ExactSignedDistancesOfPrimitives) {
  const Primitive box = Box(Eigen::Vector3d(1, 2, 3), Eigen::Vector3d(0.4, 0.6, 0.2));
  EXPECT_NEAR(SignedDistance(box, Eigen::Vector3d(1.5, 2, 3)), 0.3, 1e-12);  // face
  EXPECT_NEAR(SignedDistance(box, Eigen::Vector3d(1.5, 2.7, 3)), std::hypot(0.3, 0.4), 1e-12);
  EXPECT_NEAR(SignedDistance(box, Eigen::Vector3d(1, 2, 3)), -0.1, 1e-12);  // centre
  EXPECT_NEAR(SignedDistance(box, Eigen::Vector3d(1.15, 2, 3.05)), -0.05, 1e-12);
  const Primitive yawed =
      Box(Eigen::Vector3d::Zero(), Eigen::Vector3d(2, 0.2, 0.2), 1.5707963267948966);
  EXPECT_NEAR(SignedDistance(yawed, Eigen::Vector3d(0, 1.5, 0)), 0.5, 1e-12);  // long axis now y
  const Primitive cyl = Cylinder(Eigen::Vector3d::Zero(), 0.1, 0.4);
  EXPECT_NEAR(SignedDistance(cyl, Eigen::Vector3d(0.3, 0, 0)), 0.2, 1e-12);
  EXPECT_NEAR(SignedDistance(cyl, Eigen::Vector3d(0, 0, 0.5)), 0.3, 1e-12);
  EXPECT_NEAR(SignedDistance(cyl, Eigen::Vector3d(0.4, 0, 0.6)), std::hypot(0.3, 0.4), 1e-12);
  EXPECT_NEAR(SignedDistance(cyl, Eigen::Vector3d(0.05, 0, 0)), -0.05, 1e-12);
  EXPECT_NEAR(SignedDistance(cyl, Eigen::Vector3d(0, 0, 0.19)), -0.01, 1e-12);
  const Primitive ball = Sphere(Eigen::Vector3d(0, 0, 1), 0.5);
  EXPECT_NEAR(SignedDistance(ball, Eigen::Vector3d(0, 0, 0)), 0.5, 1e-12);
  EXPECT_NEAR(SignedDistance(ball, Eigen::Vector3d(0, 0, 1)), -0.5, 1e-12);
}

// FCL answers the same geometric question: the exact primitive distances match it outside and,
// through the penetration depth, inside.
TEST(GeometryTest, ExactDistancesAgreeWithFcl) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-0.4, 0.4);
  const Eigen::Matrix3d tilt = (Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitX()) *
                                Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()))
                                   .toRotationMatrix();
  Primitive rotated_box = Box(Eigen::Vector3d(0.1, -0.1, 0.05), Eigen::Vector3d(0.5, 0.3, 0.2));
  rotated_box.X_WS.linear() = tilt;
  const Primitive shapes[] = {rotated_box,
                              Cylinder(Eigen::Vector3d(0.05, 0.0, 0.1), 0.15, 0.4, tilt),
                              Sphere(Eigen::Vector3d(0.0, 0.1, 0.0), 0.25)};
  for (const Primitive& shape : shapes) {
    int inside = 0;
    int outside = 0;
    for (int i = 0; i < 1000; ++i) {
      const Eigen::Vector3d p(u(rng), u(rng), u(rng));
      const double exact = SignedDistance(shape, p);
      const double fcl = FclSignedDistance(shape, p);
      if (std::abs(exact) < 1e-3) continue;  // FCL switches queries at contact
      (exact < 0 ? inside : outside)++;
      EXPECT_NEAR(fcl, exact, 1e-5) << ToString(shape.type) << " at " << p.transpose();
    }
    EXPECT_GT(inside, 10) << ToString(shape.type);
    EXPECT_GT(outside, 100) << ToString(shape.type);
  }
}

TEST(GeometryTest, RejectsBadPrimitives) {
  Primitive box = Box(Eigen::Vector3d::Zero(), Eigen::Vector3d(1, -1, 1));
  EXPECT_THAT([&] { ValidatePrimitive(box); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("box 'box'")));
  Primitive ball = Sphere(Eigen::Vector3d(std::numeric_limits<double>::quiet_NaN(), 0, 0), 1);
  EXPECT_THAT([&] { ValidatePrimitive(ball); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("not finite")));
  // Finite but beyond any cell: once silently lost in the float samples.
  Primitive wide = Cylinder(Eigen::Vector3d::Zero(), 1e308, 0.1);
  EXPECT_THAT([&] { ValidatePrimitive(wide); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("must be in (0, 10000]")));
  Primitive far = Sphere(Eigen::Vector3d(0, 2e4, 0), 0.1);
  EXPECT_THAT([&] { ValidatePrimitive(far); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("from the origin")));
}

SignedDistanceField TableField(double resolution) {
  DistanceFieldParams params;
  params.resolution = resolution;
  params.max_distance = 0.4;
  const std::vector<Primitive> obstacles = {
      Box(Eigen::Vector3d(0, 0, 0.7), Eigen::Vector3d(1.0, 0.6, 0.04)),
      Cylinder(Eigen::Vector3d(0.2, 0.1, 0.78), 0.05, 0.12)};
  return BuildSignedDistanceField(
      obstacles, {}, Eigen::AlignedBox3d(Eigen::Vector3d(-1, -1, 0), Eigen::Vector3d(1, 1, 1.5)),
      params);
}

TEST(SignedDistanceFieldTest, NodesHoldTheExactClampedDistance) {
  const SignedDistanceField sdf = TableField(0.05);
  EXPECT_EQ(sdf.dims(), Eigen::Vector3i(41, 41, 31));
  const Primitive table = Box(Eigen::Vector3d(0, 0, 0.7), Eigen::Vector3d(1.0, 0.6, 0.04));
  const Primitive cup = Cylinder(Eigen::Vector3d(0.2, 0.1, 0.78), 0.05, 0.12);
  for (int k = 0; k < sdf.dims().z(); k += 3) {
    for (int j = 0; j < sdf.dims().y(); j += 2) {
      for (int i = 0; i < sdf.dims().x(); i += 2) {
        const Eigen::Vector3d p = sdf.NodePosition(i, j, k);
        const double exact =
            std::clamp(std::min(SignedDistance(table, p), SignedDistance(cup, p)), -0.4, 0.4);
        EXPECT_NEAR(sdf.NodeValue(i, j, k), exact, 1e-6);
        EXPECT_NEAR(sdf.Distance(p), exact, 1e-6);
      }
    }
  }
}

TEST(SignedDistanceFieldTest, InterpolationIsCloseAndLowerBoundHolds) {
  const SignedDistanceField sdf = TableField(0.02);
  const Primitive table = Box(Eigen::Vector3d(0, 0, 0.7), Eigen::Vector3d(1.0, 0.6, 0.04));
  const Primitive cup = Cylinder(Eigen::Vector3d(0.2, 0.1, 0.78), 0.05, 0.12);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> ux(-1.2, 1.2), uz(-0.2, 1.7);
  for (int i = 0; i < 5000; ++i) {
    const Eigen::Vector3d p(ux(rng), ux(rng), uz(rng));
    const double d = sdf.Distance(p);
    EXPECT_LE(sdf.LowerBound(p), d + 1e-6) << p.transpose();
    if (sdf.bounds().contains(p)) {
      const double exact =
          std::clamp(std::min(SignedDistance(table, p), SignedDistance(cup, p)), -0.4, 0.4);
      EXPECT_NEAR(d, exact, 0.02) << p.transpose();
    } else {
      // Clamped onto the box: never more than the exact distance to obstacles inside it.
      EXPECT_LE(d, std::min(SignedDistance(table, p), SignedDistance(cup, p)) + 1e-6);
    }
  }
}

TEST(SignedDistanceFieldTest, BatchedLookupsEqualSingleOnes) {
  const SignedDistanceField sdf = TableField(0.02);
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> ux(-1.2, 1.2), uz(-0.2, 1.7), ut(0.0, 0.3);
  const int n = 77;  // more than one internal block, not a multiple of it
  std::vector<double> x(n), y(n), z(n), threshold(n), d(n);
  for (int i = 0; i < n; ++i) {
    x[i] = ux(rng);
    y[i] = ux(rng);
    z[i] = uz(rng);
    threshold[i] = ut(rng);
  }
  x[3] = std::numeric_limits<double>::quiet_NaN();  // maps onto the grid like Distance does
  sdf.DistancesBelow(x.data(), y.data(), z.data(), threshold.data(), n, d.data());
  int interpolated = 0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d p(x[i], y[i], z[i]);
    EXPECT_EQ(d[i], sdf.DistanceBelow(p, threshold[i])) << i;
    interpolated += d[i] == sdf.Distance(p) ? 1 : 0;
  }
  EXPECT_GT(interpolated, 5);  // both branches ran
  EXPECT_LT(interpolated, n);
}

TEST(SignedDistanceFieldTest, CoarseLowerBoundHolds) {
  for (const double resolution : {0.02, 0.03}) {  // block edges fall differently
    const SignedDistanceField sdf = TableField(resolution);
    std::mt19937_64 rng(6);
    std::uniform_real_distribution<double> ux(-1.2, 1.2), uz(-0.2, 1.7);
    int tight = 0;
    for (int i = 0; i < 20000; ++i) {
      const Eigen::Vector3d p(ux(rng), ux(rng), uz(rng));
      const double d = sdf.Distance(p);
      const double coarse = sdf.CoarseLowerBound(p);
      EXPECT_LE(coarse, d) << p.transpose();
      tight += coarse > sdf.LowerBound(p) ? 1 : 0;
    }
    EXPECT_GT(tight, 1000);  // far from the obstacles it beats the node bound
  }
}

TEST(SignedDistanceFieldTest, GradientPointsAwayFromTheSurface) {
  const SignedDistanceField sdf = TableField(0.02);
  Eigen::Vector3d g;
  const double above = sdf.DistanceAndGradient(Eigen::Vector3d(-0.3, -0.1, 0.85), &g);
  EXPECT_NEAR(above, 0.13, 1e-3);
  EXPECT_TRUE(g.isApprox(Eigen::Vector3d::UnitZ(), 1e-3)) << g.transpose();
  static_cast<void>(sdf.DistanceAndGradient(Eigen::Vector3d(-0.3, -0.1, 0.55), &g));
  EXPECT_TRUE(g.isApprox(-Eigen::Vector3d::UnitZ(), 1e-3)) << g.transpose();
  static_cast<void>(sdf.DistanceAndGradient(Eigen::Vector3d(0.62, 0.01, 0.70), &g));
  EXPECT_TRUE(g.isApprox(Eigen::Vector3d::UnitX(), 1e-3)) << g.transpose();
  // Finite differences of Distance inside a cell agree with the analytic gradient.
  // The interpolant is linear along each axis inside a cell, so central differences that stay
  // in the cell (p is a cell centre, steps of 0.2 cells) are exact up to float rounding.
  const Eigen::Vector3d p(0.31, 0.15, 0.81);
  const double d = sdf.DistanceAndGradient(p, &g);
  for (int a = 0; a < 3; ++a) {
    const Eigen::Vector3d h = 0.004 * Eigen::Vector3d::Unit(a);
    EXPECT_NEAR((sdf.Distance(p + h) - sdf.Distance(p - h)) / 0.008, g[a], 1e-4);
  }
  EXPECT_NEAR(d, sdf.Distance(p), 1e-6);
}

TEST(SignedDistanceFieldTest, RejectsBadInput) {
  DistanceFieldParams params;
  params.resolution = 0.0;
  const Eigen::AlignedBox3d box(Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones());
  EXPECT_THAT([&] { static_cast<void>(BuildSignedDistanceField({}, {}, box, params)); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("resolution")));
  params.resolution = 0.05;
  // 21^3 nodes at 5 cm over the unit box: refused under a smaller node limit, accepted at it.
  params.max_nodes = int64_t{21} * 21 * 21 - 1;
  EXPECT_THAT([&] { static_cast<void>(BuildSignedDistanceField({}, {}, box, params)); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("exceed the limit")));
  params.max_nodes = int64_t{21} * 21 * 21;
  EXPECT_EQ(BuildSignedDistanceField({}, {}, box, params).dims(), Eigen::Vector3i(21, 21, 21));
  // 2e12 nodes per axis once overflowed the int count into a small field without the obstacle.
  {
    DistanceFieldParams huge;
    huge.resolution = 1.0;
    const Eigen::AlignedBox3d wide(Eigen::Vector3d::Constant(-1e12),
                                   Eigen::Vector3d::Constant(1e12));
    EXPECT_THAT([&] { static_cast<void>(BuildSignedDistanceField({}, {}, wide, huge)); },
                ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("exceed the limit")));
    huge.resolution = 1e-300;
    EXPECT_THAT(
        [&] { static_cast<void>(BuildSignedDistanceField({}, {}, box, huge)); },
        ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("resolution must be in")));
  }
  const Eigen::AlignedBox3d nan_box(Eigen::Vector3d::Constant(std::nan("")),
                                    Eigen::Vector3d::Ones());
  EXPECT_THROW(static_cast<void>(BuildSignedDistanceField({}, {}, nan_box, params)),
               std::invalid_argument);
  Primitive bad = Sphere(Eigen::Vector3d(0.5, 0.5, 0.5), std::nan(""));
  bad.name = "nan_ball";
  EXPECT_THAT([&] { static_cast<void>(BuildSignedDistanceField({bad}, {}, box, params)); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("nan_ball")));
  EXPECT_THROW(SignedDistanceField(Eigen::Vector3d::Zero(), Eigen::Vector3i(2, 2, 2), 0.1,
                                   std::vector<float>(7, 0.0f)),
               std::invalid_argument);
  std::vector<float> values(8, 0.0f);
  values[3] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(SignedDistanceField(Eigen::Vector3d::Zero(), Eigen::Vector3i(2, 2, 2), 0.1, values),
               std::invalid_argument);
}

// A block of occupied OctoMap leaves, stored as .bt, placed in the world.
std::string WriteBlockOctree(const foresight::testing::TempDir& dir, const std::string& name,
                             bool occupied) {
  octomap::OcTree tree(0.05);
  for (double x = -0.1 + 0.025; x < 0.1; x += 0.05) {
    for (double y = -0.1 + 0.025; y < 0.1; y += 0.05) {
      for (double z = -0.1 + 0.025; z < 0.1; z += 0.05) {
        tree.updateNode(octomap::point3d(x, y, z), occupied, /*lazy_eval=*/true);
      }
    }
  }
  // Deliberately no updateInnerOccupancy(): the loader must do it (service.md 3.5).
  std::string path = dir.File(name);
  EXPECT_TRUE(tree.writeBinary(path));
  return path;
}

TEST(OctreeDistanceFieldTest, MatchesTheEquivalentBoxViaFcl) {
  foresight::testing::TempDir dir;
  OctreeSource source;
  source.name = "block";
  source.path = WriteBlockOctree(dir, "block.bt", true);
  source.X_WO.translation() = Eigen::Vector3d(0.5, 0.0, 0.5);
  DistanceFieldParams params;
  params.resolution = 0.04;
  params.max_distance = 0.3;
  const Eigen::AlignedBox3d bounds(Eigen::Vector3d(0, -0.5, 0), Eigen::Vector3d(1, 0.5, 1));
  const SignedDistanceField sdf = BuildSignedDistanceField({}, {source}, bounds, params);
  const Primitive box = Box(Eigen::Vector3d(0.5, 0, 0.5), Eigen::Vector3d(0.2, 0.2, 0.2));
  int checked = 0;
  for (int k = 0; k < sdf.dims().z(); ++k) {
    for (int j = 0; j < sdf.dims().y(); ++j) {
      for (int i = 0; i < sdf.dims().x(); ++i) {
        const double exact = SignedDistance(box, sdf.NodePosition(i, j, k));
        if (exact > 0.01 && exact < 0.3) {
          EXPECT_NEAR(sdf.NodeValue(i, j, k), exact, 1e-4);
          ++checked;
        }
      }
    }
  }
  EXPECT_GT(checked, 1000);
  EXPECT_LT(sdf.Distance(Eigen::Vector3d(0.5, 0.0, 0.5)), -0.05);  // deep inside the block
  EXPECT_FLOAT_EQ(static_cast<float>(sdf.Distance(Eigen::Vector3d(0.0, -0.45, 0.0))),
                  0.3f);  // clamped far value

  const OctreeDistance tree(source.path, source.X_WO);
  EXPECT_FALSE(tree.empty());
  EXPECT_TRUE(tree.IsOccupied(Eigen::Vector3d(0.5, 0.0, 0.5)));
  EXPECT_NEAR(tree.Distance(Eigen::Vector3d(0.5, 0.0, 0.75)), 0.15, 1e-4);
}

TEST(OctreeDistanceFieldTest, TreesWithoutOccupiedLeavesNeverReachFcl) {
  foresight::testing::TempDir dir;
  OctreeSource free_only{"free", WriteBlockOctree(dir, "free.bt", false),
                         Eigen::Isometry3d::Identity(), "free.bt"};
  const OctreeDistance tree(free_only.path, Eigen::Isometry3d::Identity());
  EXPECT_TRUE(tree.empty());
  EXPECT_EQ(tree.Distance(Eigen::Vector3d::Zero()), std::numeric_limits<double>::infinity());
  EXPECT_FALSE(tree.IsOccupied(Eigen::Vector3d::Zero()));
  DistanceFieldParams params;
  params.resolution = 0.1;
  const Eigen::AlignedBox3d box(Eigen::Vector3d::Constant(-0.5), Eigen::Vector3d::Constant(0.5));
  const SignedDistanceField sdf = BuildSignedDistanceField({}, {free_only}, box, params);
  for (float v : sdf.values()) EXPECT_EQ(v, static_cast<float>(params.max_distance));
  // A file without a single node is a map that was never made, not free space.
  octomap::OcTree nothing(0.05);
  const std::string empty_path = dir.File("empty.bt");
  ASSERT_TRUE(nothing.writeBinary(empty_path));
  OctreeSource empty{"empty", empty_path, Eigen::Isometry3d::Identity(), "empty.bt"};
  EXPECT_THAT([&] { static_cast<void>(BuildSignedDistanceField({}, {empty}, box, params)); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  ::testing::AllOf(HasSubstr("'empty.bt'"), HasSubstr("no nodes"))));
}

TEST(OctreeDistanceFieldTest, ReadsFullOctreeFilesAndRejectsOtherTreeTypes) {
  foresight::testing::TempDir dir;
  octomap::OcTree tree(0.05);
  tree.updateNode(octomap::point3d(0.025f, 0.025f, 0.025f), true);
  const std::string ot = dir.File("one.ot");
  ASSERT_TRUE(tree.write(ot));
  const OctreeDistance loaded(ot, Eigen::Isometry3d::Identity());
  EXPECT_FALSE(loaded.empty());
  EXPECT_NEAR(loaded.Distance(Eigen::Vector3d(0.25, 0.025, 0.025)), 0.2, 1e-4);
  octomap::ColorOcTree colour(0.05);
  colour.updateNode(octomap::point3d(0.0f, 0.0f, 0.0f), true);
  const std::string colour_path = dir.File("colour.ot");
  ASSERT_TRUE(colour.write(colour_path));
  EXPECT_THAT([&] { OctreeDistance d(colour_path, Eigen::Isometry3d::Identity()); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("not an OcTree")));
}

TEST(OctreeDistanceFieldTest, RejectsUnreadableFiles) {
  foresight::testing::TempDir dir;
  const std::string junk = dir.Write("junk.bt", "hello");
  EXPECT_THROW(OctreeDistance(junk, Eigen::Isometry3d::Identity()), std::invalid_argument);
  const std::string txt = dir.Write("map.txt", "hello");
  EXPECT_THAT([&] { OctreeDistance(txt, Eigen::Isometry3d::Identity()); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("unknown extension")));
  EXPECT_THAT([&] { OctreeDistance(dir.File("none.ot"), Eigen::Isometry3d::Identity()); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("no such file")));
}

}  // namespace
}  // namespace foresight::planning
