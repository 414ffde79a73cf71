#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <memory>
#include <string>

#include "core/planning/geometry.h"
#include "core/planning/octree_file.h"

// Distance queries answered by FCL 0.7 (and OctoMap for octrees). FCL and OctoMap stay private
// to foresight::planning: nothing here exposes their types.
namespace foresight::planning {

// Signed distance from p_W (world, m) to the primitive computed by FCL: a distance query
// between a sphere of radius 1e-6 m at p_W and the shape, or, when they touch, minus the
// penetration depth of an FCL collision query. Meant for cross-checking SignedDistance.
[[nodiscard]] double FclSignedDistance(const Primitive& primitive, const Eigen::Vector3d& p_W);

// An OctoMap OcTree (.bt or .ot) placed in the world, queried through FCL.
class OctreeDistance {
 public:
  // Reads `path` (.bt or .ot) after CheckOctreeFile has passed its bytes. Throws
  // std::invalid_argument naming the file as `display` (default: `path`) when it cannot be read,
  // has another extension or fails the check.
  OctreeDistance(const std::string& path, const Eigen::Isometry3d& X_WO,
                 const std::string& display = "", const OctreeFileLimits& limits = {});
  ~OctreeDistance();
  OctreeDistance(const OctreeDistance&) = delete;
  OctreeDistance& operator=(const OctreeDistance&) = delete;

  // True when the tree has no occupied leaf (FCL would crash on a distance query; fcl#473).
  [[nodiscard]] bool empty() const;
  // Leaf edge length of the tree, m.
  [[nodiscard]] double resolution() const;
  // World box around every occupied leaf (empty box when empty()).
  [[nodiscard]] Eigen::AlignedBox3d occupied_bounds_W() const;
  // True when p_W lies in an occupied leaf.
  [[nodiscard]] bool IsOccupied(const Eigen::Vector3d& p_W) const;
  // Unsigned distance from p_W to the nearest occupied leaf via fcl::distance, m; 0 when p_W
  // touches one; +infinity when empty().
  [[nodiscard]] double Distance(const Eigen::Vector3d& p_W) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace foresight::planning
