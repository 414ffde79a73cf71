#include "core/planning/interference_field.h"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace foresight::planning {

InterferenceField::InterferenceField(const occupancy::GridSpec& grid, Eigen::VectorXf occupancy)
    : grid_(grid), values_(std::move(occupancy)) {
  std::ostringstream msg;
  // GridSpec::Validate lives in foresight::occupancy, which planning must not link; the same
  // checks are repeated here.
  if (!grid.origin.allFinite()) {
    msg << "interference field: grid origin must be finite, got [" << grid.origin.transpose()
        << "]";
  } else if (!(grid.voxel_size > 0.0 && std::isfinite(grid.voxel_size))) {
    msg << "interference field: voxel size must be positive and finite, got " << grid.voxel_size;
  } else if (grid.dims.minCoeff() <= 0) {
    msg << "interference field: grid dims must be positive, got [" << grid.dims.transpose() << "]";
  } else if (grid.size() > (int64_t{1} << 31)) {
    msg << "interference field: " << grid.size() << " voxels exceed 2^31";
  } else if (values_.size() != grid.size()) {
    msg << "interference field: " << values_.size() << " values for a grid of " << grid.size()
        << " voxels (dims [" << grid.dims.transpose() << "])";
  }
  if (msg.str().empty()) {
    support_W_.setEmpty();
    for (Eigen::Index i = 0; i < values_.size(); ++i) {
      const float v = values_[i];
      if (!(v >= 0.0f && v <= 1.0f)) {
        msg << "interference field: value " << v << " at voxel " << i << " outside [0, 1]";
        break;
      }
      if (v > 0.0f) {
        const Eigen::Vector3d c = grid.Center(i);
        const Eigen::Vector3d half = Eigen::Vector3d::Constant(0.5 * grid.voxel_size);
        support_W_.extend(c - half);
        support_W_.extend(c + half);
        total_ += v;
      }
    }
  }
  if (!msg.str().empty()) throw std::invalid_argument(msg.str());
  inv_voxel_size_ = 1.0 / grid.voxel_size;
}

InterferenceField InterferenceField::Zero(const occupancy::GridSpec& grid) {
  if (!(grid.dims.minCoeff() > 0) || grid.size() > (int64_t{1} << 31)) {
    // Let the constructor produce the message.
    return InterferenceField(grid, Eigen::VectorXf());
  }
  return InterferenceField(grid, Eigen::VectorXf::Zero(static_cast<Eigen::Index>(grid.size())));
}

}  // namespace foresight::planning
