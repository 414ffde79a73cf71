#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <memory>
#include <string>
#include <vector>

namespace foresight::planning {

// A closed triangle mesh in its own frame S, m. Rows 0..2 of `vertices` are x, y, z; each column
// of `triangles` holds three vertex indices, counter-clockwise seen from outside.
struct TriangleMesh {
  Eigen::Matrix3Xd vertices;
  Eigen::Matrix3Xi triangles;
};

// One collision shape of a robot link, placed in the link frame L (URDF conventions: a box is
// centred on its frame, a cylinder and a capsule run along the frame's z axis).
struct LinkShape {
  enum class Kind { kSphere, kBox, kCylinder, kCapsule, kMesh };
  Kind kind = Kind::kSphere;
  Eigen::Isometry3d X_LS = Eigen::Isometry3d::Identity();  // shape frame in the link frame
  Eigen::Vector3d size = Eigen::Vector3d::Zero();          // box: full edge lengths, m
  double radius = 0.0;                                     // sphere, cylinder and capsule radius, m
  double length = 0.0;  // cylinder length; capsule: length of its cylindrical part, m
  std::shared_ptr<const TriangleMesh> mesh;  // kMesh: the mesh, already scaled, in S
  std::string source;                        // where it came from, for messages
};
[[nodiscard]] const char* ToString(LinkShape::Kind kind);

// A sphere of a cover, in the link frame L.
struct CoverSphere {
  Eigen::Vector3d p_LC = Eigen::Vector3d::Zero();  // centre, m
  double radius = 0.0;                             // m
};

// How shapes other than spheres are covered by spheres.
struct SphereCoverParams {
  // Largest distance from any point of the cover to the shape, m (> 0): the cover contains the
  // shape and sticks out of it by at most this. At 3 cm a cylinder of up to 7 cm radius needs
  // only spheres on its axis (a few per link); thicker shapes and tighter bounds need rings of
  // small spheres along their edges (docs/robots.md has the counts).
  double tolerance = 0.03;
  // Spheres one shape may need at that tolerance (>= 1); beyond it the cover is refused.
  int max_spheres_per_shape = 64;
};

// The cover of one shape and what it achieved.
struct ShapeCover {
  std::vector<CoverSphere> spheres;  // in the link frame L
  // Worst distance from the cover to the shape measured on points of every sphere's surface, m
  // (<= tolerance by construction; 0 for a sphere, which covers itself exactly).
  double excess = 0.0;
};

// Covers `shape` with spheres (a sphere shape exactly, by itself). Every point of the shape lies
// in some sphere, and no point of any sphere lies farther than params.tolerance from the shape
// (each sphere is centred inside the shape and its radius is the centre's depth plus at most the
// tolerance). Deterministic. Throws std::invalid_argument naming shape.source for a size that is
// not positive and finite, a non-finite pose, an empty or non-finite mesh, invalid params, or a
// cover that needs more than params.max_spheres_per_shape spheres.
[[nodiscard]] ShapeCover CoverShape(const LinkShape& shape, const SphereCoverParams& params);

// Signed distance from p_L (link frame, m) to the shape's surface: negative inside, m. Exact for
// the primitives; for a mesh the distance to the nearest triangle, negative where the mesh's
// generalised winding number exceeds 1/2.
[[nodiscard]] double ShapeSignedDistance(const LinkShape& shape, const Eigen::Vector3d& p_L);

}  // namespace foresight::planning
