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

double InterferenceField::SumAt(const double* x, const double* y, const double* z, int n) const {
  const double ox = grid_.origin.x();
  const double oy = grid_.origin.y();
  const double oz = grid_.origin.z();
  const double nx = grid_.dims.x();
  const double ny = grid_.dims.y();
  const double nz = grid_.dims.z();
  const int64_t sy = grid_.dims.x();
  const int64_t sz = int64_t{grid_.dims.x()} * grid_.dims.y();
  const float* values = values_.data();
  double sum = 0.0;
  for (int i = 0; i < n; ++i) {
    // As GridSpec::IndexOf: the range test in floating point (it also rejects NaN), and the
    // integer conversion only of in-range coordinates.
    const double u = (x[i] - ox) * inv_voxel_size_;
    const double v = (y[i] - oy) * inv_voxel_size_;
    const double w = (z[i] - oz) * inv_voxel_size_;
    const bool inside = u >= 0.0 && v >= 0.0 && w >= 0.0 && u < nx && v < ny && w < nz;
    const int64_t index = static_cast<int64_t>(inside ? u : 0.0) +
                          sy * static_cast<int64_t>(inside ? v : 0.0) +
                          sz * static_cast<int64_t>(inside ? w : 0.0);
    sum += inside ? values[index] : 0.0f;
  }
  return sum;
}

InterferenceField InterferenceField::Zero(const occupancy::GridSpec& grid) {
  if (!(grid.dims.minCoeff() > 0) || grid.size() > (int64_t{1} << 31)) {
    // Let the constructor produce the message.
    return InterferenceField(grid, Eigen::VectorXf());
  }
  return InterferenceField(grid, Eigen::VectorXf::Zero(static_cast<Eigen::Index>(grid.size())));
}

}  // namespace foresight::planning
