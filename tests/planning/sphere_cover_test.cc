#include "core/planning/sphere_cover.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

LinkShape Box(double x, double y, double z) {
  LinkShape s;
  s.kind = LinkShape::Kind::kBox;
  s.size = Eigen::Vector3d(x, y, z);
  s.source = "box";
  return s;
}

LinkShape Cylinder(double r, double l) {
  LinkShape s;
  s.kind = LinkShape::Kind::kCylinder;
  s.radius = r;
  s.length = l;
  s.source = "cylinder";
  return s;
}

LinkShape Capsule(double r, double l) {
  LinkShape s = Cylinder(r, l);
  s.kind = LinkShape::Kind::kCapsule;
  s.source = "capsule";
  return s;
}

// A closed, outward-oriented mesh of the box of half sizes h, centred at the origin.
LinkShape MeshBox(const Eigen::Vector3d& h) {
  auto mesh = std::make_shared<TriangleMesh>();
  mesh->vertices.resize(3, 8);
  for (int i = 0; i < 8; ++i) {
    mesh->vertices.col(i) = Eigen::Vector3d((i & 1) ? h.x() : -h.x(), (i & 2) ? h.y() : -h.y(),
                                            (i & 4) ? h.z() : -h.z());
  }
  const int faces[12][3] = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                            {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  mesh->triangles.resize(3, 12);
  for (int t = 0; t < 12; ++t)
    mesh->triangles.col(t) = Eigen::Vector3i(faces[t][0], faces[t][1], faces[t][2]);
  LinkShape s;
  s.kind = LinkShape::Kind::kMesh;
  s.mesh = mesh;
  s.source = "mesh box";
  return s;
}

// Random points of the shape (rejection sampling in a box around it, link frame).
std::vector<Eigen::Vector3d> InsidePoints(const LinkShape& shape, double half, int count,
                                          uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-half, half);
  std::vector<Eigen::Vector3d> out;
  while (static_cast<int>(out.size()) < count) {
    const Eigen::Vector3d p = shape.X_LS * Eigen::Vector3d(u(rng), u(rng), u(rng));
    if (ShapeSignedDistance(shape, p) <= 0.0) out.push_back(p);
  }
  return out;
}

// The two properties the cover promises: it contains the shape, and no point of it lies farther
// than the tolerance from the shape.
void ExpectTightCover(const LinkShape& shape, double half, const SphereCoverParams& params) {
  const ShapeCover cover = CoverShape(shape, params);
  ASSERT_FALSE(cover.spheres.empty());
  EXPECT_LE(cover.excess, params.tolerance + 1e-12) << shape.source;
  for (const Eigen::Vector3d& p : InsidePoints(shape, half, 20000, 7)) {
    bool inside = false;
    for (const CoverSphere& s : cover.spheres) {
      if ((p - s.p_LC).norm() <= s.radius) {
        inside = true;
        break;
      }
    }
    ASSERT_TRUE(inside) << shape.source << ": point " << p.transpose() << " not covered";
  }
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  double worst = 0.0;
  for (const CoverSphere& s : cover.spheres) {
    for (int k = 0; k < 400; ++k) {
      const Eigen::Vector3d dir = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
      worst = std::max(worst, ShapeSignedDistance(shape, s.p_LC + s.radius * dir));
    }
  }
  EXPECT_LE(worst, params.tolerance + 1e-9) << shape.source;
  // A tight bound is not met by accident: the cover does come close to it.
  EXPECT_GT(worst, 0.3 * params.tolerance) << shape.source;
}

TEST(SphereCoverTest, SphereIsItsOwnCover) {
  LinkShape s;
  s.kind = LinkShape::Kind::kSphere;
  s.radius = 0.07;
  s.X_LS.translation() = Eigen::Vector3d(0.1, -0.2, 0.3);
  const ShapeCover cover = CoverShape(s, {});
  ASSERT_EQ(cover.spheres.size(), 1u);
  EXPECT_EQ(cover.spheres[0].radius, 0.07);
  EXPECT_EQ(cover.spheres[0].p_LC, Eigen::Vector3d(0.1, -0.2, 0.3));
  EXPECT_EQ(cover.excess, 0.0);
}

TEST(SphereCoverTest, BoxCylinderCapsuleCoversAreTightAtTwoTolerances) {
  for (const double tolerance : {0.02, 0.01}) {
    SphereCoverParams params;
    params.tolerance = tolerance;
    params.max_spheres_per_shape = 400;
    ExpectTightCover(Box(0.12, 0.08, 0.2), 0.11, params);
    ExpectTightCover(Cylinder(0.05, 0.16), 0.1, params);
    ExpectTightCover(Capsule(0.04, 0.2), 0.15, params);
  }
}

TEST(SphereCoverTest, PlacedAndThinShapesAreCovered) {
  SphereCoverParams params;
  params.max_spheres_per_shape = 200;
  LinkShape plate = Box(0.2, 0.15, 0.004);  // thinner than the tolerance
  plate.X_LS.linear() =
      Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  plate.X_LS.translation() = Eigen::Vector3d(0.05, 0.0, -0.1);
  ExpectTightCover(plate, 0.15, params);
  LinkShape rod = Cylinder(0.005, 0.3);
  rod.X_LS.linear() = Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  ExpectTightCover(rod, 0.2, params);
}

TEST(SphereCoverTest, MeshCoverMatchesTheSolidItBounds) {
  SphereCoverParams params;
  params.max_spheres_per_shape = 200;
  LinkShape mesh = MeshBox(Eigen::Vector3d(0.05, 0.03, 0.08));
  mesh.X_LS.translation() = Eigen::Vector3d(0.0, 0.1, 0.0);
  // The mesh's signed distance is that of the box it encloses.
  const LinkShape box = [] {
    LinkShape b = Box(0.1, 0.06, 0.16);
    b.X_LS.translation() = Eigen::Vector3d(0.0, 0.1, 0.0);
    return b;
  }();
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-0.12, 0.12);
  for (int k = 0; k < 500; ++k) {
    const Eigen::Vector3d p(u(rng), 0.1 + u(rng), u(rng));
    EXPECT_NEAR(ShapeSignedDistance(mesh, p), ShapeSignedDistance(box, p), 1e-9) << p.transpose();
  }
  ExpectTightCover(mesh, 0.12, params);
}

TEST(SphereCoverTest, TighterToleranceNeedsMoreSpheres) {
  SphereCoverParams coarse;
  coarse.tolerance = 0.03;
  SphereCoverParams fine;
  fine.tolerance = 0.01;
  fine.max_spheres_per_shape = 400;
  const LinkShape c = Cylinder(0.05, 0.2);
  EXPECT_LT(CoverShape(c, coarse).spheres.size(), CoverShape(c, fine).spheres.size());
}

TEST(SphereCoverTest, DeterministicForTheSameShape) {
  const LinkShape c = Cylinder(0.06, 0.25);
  const ShapeCover a = CoverShape(c, {});
  const ShapeCover b = CoverShape(c, {});
  ASSERT_EQ(a.spheres.size(), b.spheres.size());
  for (size_t i = 0; i < a.spheres.size(); ++i) {
    EXPECT_EQ(a.spheres[i].p_LC, b.spheres[i].p_LC);
    EXPECT_EQ(a.spheres[i].radius, b.spheres[i].radius);
  }
}

TEST(SphereCoverTest, RefusesACoverOverTheCapAndBadShapes) {
  SphereCoverParams params;
  params.tolerance = 0.01;
  params.max_spheres_per_shape = 8;
  try {
    (void)CoverShape(Box(0.2, 0.2, 0.2), params);
    FAIL() << "expected a refusal";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("box"));
    EXPECT_THAT(e.what(), HasSubstr("more than 8 spheres"));
  }
  EXPECT_THROW((void)CoverShape(Box(0.1, -0.1, 0.1), {}), std::invalid_argument);
  EXPECT_THROW((void)CoverShape(Cylinder(std::nan(""), 0.1), {}), std::invalid_argument);
  LinkShape moved = Box(0.1, 0.1, 0.1);
  moved.X_LS.translation().x() = std::numeric_limits<double>::infinity();
  EXPECT_THROW((void)CoverShape(moved, {}), std::invalid_argument);
  LinkShape empty;
  empty.kind = LinkShape::Kind::kMesh;
  empty.mesh = std::make_shared<TriangleMesh>();
  EXPECT_THROW((void)CoverShape(empty, {}), std::invalid_argument);
  SphereCoverParams zero;
  zero.tolerance = 0.0;
  EXPECT_THROW((void)CoverShape(Box(0.1, 0.1, 0.1), zero), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::planning
