#include "core/planning/geometry.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace foresight::planning {

const char* ToString(ShapeType type) {
  switch (type) {
    case ShapeType::kBox:
      return "box";
    case ShapeType::kCylinder:
      return "cylinder";
    case ShapeType::kSphere:
      return "sphere";
  }
  return "unknown";
}

void ValidatePrimitive(const Primitive& primitive) {
  const auto fail = [&primitive](const std::string& what) {
    std::ostringstream msg;
    msg << ToString(primitive.type) << " '" << primitive.name << "': " << what;
    throw std::invalid_argument(msg.str());
  };
  if (!primitive.X_WS.matrix().allFinite()) fail("pose is not finite");
  if (!(primitive.X_WS.translation().cwiseAbs().maxCoeff() <= kMaxPrimitiveExtent)) {
    std::ostringstream s;
    s << "position [" << primitive.X_WS.translation().transpose() << "] is more than "
      << kMaxPrimitiveExtent << " m from the origin";
    fail(s.str());
  }
  const auto positive = [](double v) {
    return std::isfinite(v) && v > 0.0 && v <= kMaxPrimitiveExtent;
  };
  switch (primitive.type) {
    case ShapeType::kBox:
      if (!positive(primitive.size.x()) || !positive(primitive.size.y()) ||
          !positive(primitive.size.z())) {
        std::ostringstream s;
        s << "size must be in (0, " << kMaxPrimitiveExtent << "] m, got ["
          << primitive.size.transpose() << "]";
        fail(s.str());
      }
      break;
    case ShapeType::kCylinder:
      if (!positive(primitive.radius) || !positive(primitive.length)) {
        std::ostringstream s;
        s << "radius and length must be in (0, " << kMaxPrimitiveExtent << "] m, got radius "
          << primitive.radius << " length " << primitive.length;
        fail(s.str());
      }
      break;
    case ShapeType::kSphere:
      if (!positive(primitive.radius)) {
        std::ostringstream s;
        s << "radius must be in (0, " << kMaxPrimitiveExtent << "] m, got " << primitive.radius;
        fail(s.str());
      }
      break;
  }
}

double SignedDistance(const Primitive& primitive, const Eigen::Vector3d& p_W) {
  const Eigen::Vector3d p = primitive.X_WS.inverse(Eigen::Isometry) * p_W;
  switch (primitive.type) {
    case ShapeType::kSphere:
      return p.norm() - primitive.radius;
    case ShapeType::kBox: {
      const Eigen::Vector3d q = p.cwiseAbs() - 0.5 * primitive.size;
      const double outside = q.cwiseMax(0.0).norm();
      const double inside = std::min(q.maxCoeff(), 0.0);
      return outside + inside;
    }
    case ShapeType::kCylinder: {
      const Eigen::Vector2d q(std::hypot(p.x(), p.y()) - primitive.radius,
                              std::abs(p.z()) - 0.5 * primitive.length);
      const double outside = q.cwiseMax(0.0).norm();
      const double inside = std::min(q.maxCoeff(), 0.0);
      return outside + inside;
    }
  }
  return 0.0;
}

}  // namespace foresight::planning
