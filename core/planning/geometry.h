#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>

namespace foresight::planning {

enum class ShapeType { kBox, kCylinder, kSphere };

[[nodiscard]] const char* ToString(ShapeType type);

// A static obstacle primitive, centred on its frame S (FCL's conventions).
struct Primitive {
  std::string name;                                        // for messages
  ShapeType type = ShapeType::kBox;                        //
  Eigen::Isometry3d X_WS = Eigen::Isometry3d::Identity();  // shape frame in the world
  Eigen::Vector3d size = Eigen::Vector3d::Zero();  // box: full edge lengths along S's x, y, z, m
  double radius = 0.0;                             // cylinder and sphere radius, m
  double length = 0.0;                             // cylinder: full length along S's z, m
};

// Largest size and distance from the world origin of a primitive, m: far beyond any robot cell,
// small enough that squared distances and the float samples of a distance field stay exact.
inline constexpr double kMaxPrimitiveExtent = 1e4;

// Throws std::invalid_argument naming the primitive when a size is not positive and finite, a
// size or the position exceeds kMaxPrimitiveExtent, or the pose is not finite.
void ValidatePrimitive(const Primitive& primitive);

// Exact signed Euclidean distance from p_W (world, m) to the primitive's surface: positive
// outside, negative inside, m.
[[nodiscard]] double SignedDistance(const Primitive& primitive, const Eigen::Vector3d& p_W);

}  // namespace foresight::planning
