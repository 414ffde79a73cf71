#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>

namespace foresight::occupancy {

// An axis-aligned regular voxel grid over the workspace, in the world frame. Voxel (i, j, k)
// covers [origin + (i, j, k) * voxel_size, origin + (i+1, j+1, k+1) * voxel_size).
// Linear index = i + dims.x * (j + dims.y * k).
struct GridSpec {
  Eigen::Vector3d origin = Eigen::Vector3d(-1.0, -2.5, 0.0);  // min corner, m, world frame
  Eigen::Vector3i dims = Eigen::Vector3i(40, 40, 40);         // voxels along x, y, z
  double voxel_size = 0.05;                                   // edge length, m

  int64_t size() const { return int64_t{dims.x()} * dims.y() * dims.z(); }
  Eigen::Vector3d max_corner() const { return origin + voxel_size * dims.cast<double>(); }

  // Throws std::invalid_argument for a non-positive or non-finite size, non-finite origin,
  // non-positive dims, or more than 2^31 voxels.
  void Validate() const;

  // Linear index of the voxel holding p_W, or -1 when p_W lies outside the grid.
  int64_t IndexOf(const Eigen::Vector3d& p_W) const { return IndexOf(p_W, 1.0 / voxel_size); }

  // As IndexOf(p_W), with inv_voxel_size = 1.0 / voxel_size computed once by the caller (loops
  // over many points); gives exactly the same result. Also taking the coordinates one by one.
  int64_t IndexOf(const Eigen::Vector3d& p_W, double inv_voxel_size) const {
    return IndexOf(p_W.x(), p_W.y(), p_W.z(), inv_voxel_size);
  }
  int64_t IndexOf(double x_W, double y_W, double z_W, double inv_voxel_size) const {
    const double u = (x_W - origin.x()) * inv_voxel_size;
    const double v = (y_W - origin.y()) * inv_voxel_size;
    const double w = (z_W - origin.z()) * inv_voxel_size;
    // Range check in floating point before converting (a huge or infinite coordinate must not
    // reach the integer cast); the negated form also rejects NaN.
    if (!(u >= 0.0 && v >= 0.0 && w >= 0.0 && u < dims.x() && v < dims.y() && w < dims.z())) {
      return -1;
    }
    const int64_t i = static_cast<int64_t>(u);
    const int64_t j = static_cast<int64_t>(v);
    const int64_t k = static_cast<int64_t>(w);
    return i + dims.x() * (j + int64_t{dims.y()} * k);
  }

  // Centre of the voxel with linear index `index` (0 <= index < size()).
  Eigen::Vector3d Center(int64_t index) const {
    const int64_t i = index % dims.x();
    const int64_t j = (index / dims.x()) % dims.y();
    const int64_t k = index / (int64_t{dims.x()} * dims.y());
    return origin + voxel_size * (Eigen::Vector3d(i, j, k) + Eigen::Vector3d::Constant(0.5));
  }

  bool operator==(const GridSpec& o) const {
    return origin == o.origin && dims == o.dims && voxel_size == o.voxel_size;
  }
};

}  // namespace foresight::occupancy
