#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>

#include "core/occupancy/grid_spec.h"

namespace foresight::planning {

// The human as the planner sees it: a per-voxel occupancy value in [0, 1] (current or predicted,
// the caller decides) on an occupancy::GridSpec voxel grid, world frame. Immutable; share it
// between planning threads as std::shared_ptr<const InterferenceField>.
class InterferenceField {
 public:
  // occupancy: grid.size() values, linear index as GridSpec::IndexOf. Throws
  // std::invalid_argument for an invalid grid (non-finite origin, non-positive or non-finite
  // voxel size, non-positive dims, more than 2^31 voxels), a size mismatch, or a value that is
  // NaN or outside [0, 1] (naming its index).
  InterferenceField(const occupancy::GridSpec& grid, Eigen::VectorXf occupancy);

  // An all-zero field on `grid`.
  [[nodiscard]] static InterferenceField Zero(const occupancy::GridSpec& grid);

  [[nodiscard]] const occupancy::GridSpec& grid() const { return grid_; }
  [[nodiscard]] const Eigen::VectorXf& values() const { return values_; }

  // Occupancy of the voxel holding p_W (world, m), the voxel GridSpec::IndexOf finds; 0 outside
  // the grid (or for NaN).
  [[nodiscard]] float At(const Eigen::Vector3d& p_W) const {
    const int64_t index = grid_.IndexOf(p_W, inv_voxel_size_);
    return index < 0 ? 0.0f : values_[static_cast<Eigen::Index>(index)];
  }

  // Sum of At over n points (world, m, as separate x, y, z arrays), in order: the same value as
  // adding At(p_i) one by one, in one branch-free pass. Allocation-free.
  [[nodiscard]] double SumAt(const double* x, const double* y, const double* z, int n) const;

  // World box around every voxel with a non-zero value; empty when the field is all zero.
  [[nodiscard]] const Eigen::AlignedBox3d& support_W() const { return support_W_; }
  // Sum of all values (expected number of occupied voxels).
  [[nodiscard]] double total() const { return total_; }

 private:
  occupancy::GridSpec grid_;
  Eigen::VectorXf values_;
  double inv_voxel_size_ = 0.0;
  Eigen::AlignedBox3d support_W_;
  double total_ = 0.0;
};

}  // namespace foresight::planning
