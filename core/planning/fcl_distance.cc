#include "core/planning/fcl_distance.h"

#include <fcl/geometry/octree/octree.h>
#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/cylinder.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/narrowphase/collision.h>
#include <fcl/narrowphase/collision_object.h>
#include <fcl/narrowphase/distance.h>
#include <octomap/AbstractOcTree.h>
#include <octomap/OcTree.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "core/common/demand.h"

namespace foresight::planning {
namespace {

constexpr double kProbeRadius = 1e-6;

std::shared_ptr<fcl::CollisionGeometryd> MakeShape(const Primitive& p) {
  switch (p.type) {
    case ShapeType::kBox:
      return std::make_shared<fcl::Boxd>(p.size.x(), p.size.y(), p.size.z());
    case ShapeType::kCylinder:
      return std::make_shared<fcl::Cylinderd>(p.radius, p.length);
    case ShapeType::kSphere:
      return std::make_shared<fcl::Sphered>(p.radius);
  }
  return nullptr;
}

fcl::Transform3d ToFcl(const Eigen::Isometry3d& X) {
  fcl::Transform3d T = fcl::Transform3d::Identity();
  T.linear() = X.linear();
  T.translation() = X.translation();
  return T;
}

fcl::CollisionObjectd MakeProbe(const Eigen::Vector3d& p_W) {
  fcl::Transform3d T = fcl::Transform3d::Identity();
  T.translation() = p_W;
  return fcl::CollisionObjectd(std::make_shared<fcl::Sphered>(kProbeRadius), T);
}

}  // namespace

double FclSignedDistance(const Primitive& primitive, const Eigen::Vector3d& p_W) {
  ValidatePrimitive(primitive);
  fcl::CollisionObjectd shape(MakeShape(primitive), ToFcl(primitive.X_WS));
  fcl::CollisionObjectd probe = MakeProbe(p_W);
  fcl::DistanceRequestd distance_request;
  fcl::DistanceResultd distance_result;
  fcl::distance(&probe, &shape, distance_request, distance_result);
  if (distance_result.min_distance > 0.0) return distance_result.min_distance + kProbeRadius;

  fcl::CollisionRequestd collision_request(1, /*enable_contact=*/true);
  fcl::CollisionResultd collision_result;
  fcl::collide(&probe, &shape, collision_request, collision_result);
  if (collision_result.numContacts() == 0) return 0.0;
  return -(collision_result.getContact(0).penetration_depth - kProbeRadius);
}

struct OctreeDistance::Impl {
  std::shared_ptr<const octomap::OcTree> tree;
  std::shared_ptr<fcl::OcTreed> fcl_tree;
  Eigen::Isometry3d X_WO;
  Eigen::AlignedBox3d bounds_W;
  bool empty = true;
};

OctreeDistance::OctreeDistance(const std::string& path, const Eigen::Isometry3d& X_WO,
                               const std::string& display, const OctreeFileLimits& limits)
    : impl_(std::make_unique<Impl>()) {
  const std::string name = "octree '" + (display.empty() ? path : display) + "'";
  const auto fail = [&name](const std::string& what) {
    throw std::invalid_argument(name + ": " + what);
  };
  if (!X_WO.matrix().allFinite()) fail("pose is not finite");
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) fail("no such file");
  const std::string ext = std::filesystem::path(path).extension().string();
  OctreeFormat format = OctreeFormat::kBinary;
  if (ext == ".ot") {
    format = OctreeFormat::kFull;
  } else if (ext != ".bt") {
    fail("unknown extension '" + ext + "' (expected .bt or .ot)");
  }
  // Checked before OctoMap reads it: OctoMap's readers trust the file's structure.
  const uintmax_t bytes_on_disk = std::filesystem::file_size(path, ec);
  if (ec || bytes_on_disk > static_cast<uintmax_t>(limits.max_bytes)) {
    fail(ec ? std::string("cannot read the file")
            : "the file has " + std::to_string(bytes_on_disk) + " bytes, more than the limit of " +
                  std::to_string(limits.max_bytes));
  }
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream text;
    text << in.rdbuf();
    if (!in) fail("cannot read the file");
    bytes = text.str();
  }
  const OctreeFileInfo info = CheckOctreeFile(bytes, format, name, limits);
  auto tree = std::make_shared<octomap::OcTree>(info.resolution);
  std::istringstream data(bytes.substr(info.data_offset));
  if (format == OctreeFormat::kFull) {
    tree->readData(data);
  } else {
    tree->readBinaryData(data);
  }
  // The check walked the same structure: OctoMap must have read exactly those nodes.
  FORESIGHT_DEMAND(static_cast<int64_t>(tree->size()) == info.nodes);
  // A tree saved with lazy updates would hide obstacles from FCL (reference/service.md 3.5).
  tree->updateInnerOccupancy();

  impl_->X_WO = X_WO;
  impl_->bounds_W.setEmpty();
  if (tree->getRoot() != nullptr) {
    for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
      if (!tree->isNodeOccupied(*it)) continue;
      impl_->empty = false;
      const double h = 0.5 * it.getSize();
      const Eigen::Vector3d c(it.getX(), it.getY(), it.getZ());
      for (int corner = 0; corner < 8; ++corner) {
        const Eigen::Vector3d offset((corner & 1) ? h : -h, (corner & 2) ? h : -h,
                                     (corner & 4) ? h : -h);
        impl_->bounds_W.extend(X_WO * (c + offset));
      }
    }
  }
  impl_->tree = tree;
  if (!impl_->empty) impl_->fcl_tree = std::make_shared<fcl::OcTreed>(impl_->tree);
}

OctreeDistance::~OctreeDistance() = default;

bool OctreeDistance::empty() const { return impl_->empty; }

double OctreeDistance::resolution() const { return impl_->tree->getResolution(); }

Eigen::AlignedBox3d OctreeDistance::occupied_bounds_W() const { return impl_->bounds_W; }

bool OctreeDistance::IsOccupied(const Eigen::Vector3d& p_W) const {
  if (impl_->empty) return false;
  const Eigen::Vector3d p_O = impl_->X_WO.inverse(Eigen::Isometry) * p_W;
  const octomap::OcTreeNode* node = impl_->tree->search(p_O.x(), p_O.y(), p_O.z());
  return node != nullptr && impl_->tree->isNodeOccupied(node);
}

double OctreeDistance::Distance(const Eigen::Vector3d& p_W) const {
  // FCL 0.7 dereferences the root of an empty tree in distance() (fcl#473): never ask it.
  if (impl_->empty) return std::numeric_limits<double>::infinity();
  fcl::CollisionObjectd tree_object(impl_->fcl_tree, ToFcl(impl_->X_WO));
  fcl::CollisionObjectd probe = MakeProbe(p_W);
  fcl::DistanceRequestd request;
  fcl::DistanceResultd result;
  try {
    fcl::distance(&probe, &tree_object, request, result);
  } catch (const std::exception&) {
    // GJK/EPA throw std::logic_error on degenerate configurations (fcl#395, #398): a query
    // that fails counts as touching, the conservative answer for a planner.
    return 0.0;
  }
  if (!std::isfinite(result.min_distance)) return 0.0;
  return std::max(0.0, result.min_distance + kProbeRadius);
}

}  // namespace foresight::planning
