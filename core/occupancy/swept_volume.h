#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/motion/human_model.h"
#include "core/occupancy/grid_spec.h"

namespace foresight::occupancy {

// A set of voxels of one grid: the voxels a human body sweeps along a motion (or, from
// CurrentOccupancy, covers at one posture). Immutable once built; share it as
// std::shared_ptr<const SweptVolume>. Membership is O(1) (a dense bit array over the grid) and the
// members are also kept as a sorted list of linear indices for iteration.
class SweptVolume {
 public:
  // The empty set on `grid`. Throws std::invalid_argument if the grid is invalid.
  explicit SweptVolume(const GridSpec& grid);

  // The set of the given linear indices of `grid` (how a model bundle rebuilds it from a file).
  // Throws std::invalid_argument if the grid is invalid or the indices are not strictly
  // increasing (sorted, unique) within [0, grid.size()).
  SweptVolume(const GridSpec& grid, std::vector<int64_t> sorted_indices);

  const GridSpec& grid() const { return grid_; }

  // Whether the voxel with this linear index is in the set; false for an index outside the grid.
  bool Contains(int64_t index) const {
    if (index < 0 || index >= grid_.size()) return false;
    return (bits_[static_cast<size_t>(index) >> 6] >> (index & 63)) & 1u;
  }
  // Whether the voxel holding the world point p_W (m) is in the set; false outside the grid.
  bool Contains(const Eigen::Vector3d& p_W) const { return Contains(grid_.IndexOf(p_W)); }

  // Linear indices of the members, strictly increasing.
  const std::vector<int64_t>& indices() const { return indices_; }
  // Number of member voxels.
  int64_t size() const { return static_cast<int64_t>(indices_.size()); }
  bool empty() const { return indices_.empty(); }
  // Member count times the voxel volume, m^3.
  double volume() const;

  // Same grid and same voxels.
  bool operator==(const SweptVolume& other) const {
    return grid_ == other.grid_ && indices_ == other.indices_;
  }
  bool operator!=(const SweptVolume& other) const { return !(*this == other); }

 private:
  GridSpec grid_;
  std::vector<uint64_t> bits_;  // bit (index % 64) of word (index / 64) set for members
  std::vector<int64_t> indices_;
};

// How ComputeSweptVolume samples the body along a motion.
struct SweptVolumeParams {
  // Spacing of the surface samples on the body, m (the authors used 0.02 with 0.05 m voxels).
  double surface_step = 0.02;
  // The path is subdivided until no surface point moves further than this between consecutive
  // sampled postures, m; 0 means half the grid's voxel size.
  double max_point_displacement = 0.0;
  // Also mark the voxels whose centre lies inside a body capsule at a sampled posture (a solid
  // swept volume); false marks only the voxels the body surface passes through, as the authors
  // did.
  bool fill_interior = false;
  // Upper bound on the postures sampled along the whole path; a path that would need more (a
  // jump of many metres between two postures) is rejected.
  int max_samples = 100000;
};

// The voxels of `grid` that the body of `model` sweeps while moving along q_path: the postures
// in q_path (rows = 12 DoF in motion::HumanDof order, cols = postures, at least one) joined by
// linear interpolation in joint space, sub-sampled adaptively (see SweptVolumeParams). Surface
// points outside the grid are ignored. Throws std::invalid_argument for a path with a row count
// other than 12, no columns or a non-finite value, an invalid grid or parameters, or a path that
// needs more than params.max_samples postures.
[[nodiscard]] SweptVolume ComputeSweptVolume(const motion::HumanModel& model,
                                             const Eigen::Ref<const Eigen::MatrixXd>& q_path,
                                             const GridSpec& grid,
                                             const SweptVolumeParams& params = {});

// How CurrentOccupancy turns one posture into voxels.
struct CurrentOccupancyParams {
  // Spacing of the surface samples on the body, m.
  double surface_step = 0.02;
  // Also mark every voxel whose centre lies within this distance of a surface point, m (0: only
  // the voxels holding a surface point).
  double dilation_radius = 0.0;
  // Also mark the voxels whose centre lies inside a body capsule (see SweptVolumeParams).
  bool fill_interior = false;
};

// The voxels of `grid` the body of `model` occupies at posture q (12 DoF, motion::HumanDof
// order): the paper's baseline, which ignores where the person is going. With default parameters
// it equals ComputeSweptVolume of the one-column path q. Throws std::invalid_argument for q of
// size other than 12 or non-finite, an invalid grid, or a negative or non-finite parameter.
[[nodiscard]] SweptVolume CurrentOccupancy(const motion::HumanModel& model,
                                           const Eigen::Ref<const Eigen::VectorXd>& q,
                                           const GridSpec& grid,
                                           const CurrentOccupancyParams& params = {});

}  // namespace foresight::occupancy
