#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/common/cancel.h"
#include "core/planning/geometry.h"

namespace foresight::planning {

// How a signed distance field is sampled, and the bounds on the work of building it (a service
// lowers them for scenes its clients send).
struct DistanceFieldParams {
  double resolution = 0.03;   // node spacing, m, [kMinResolution, kMaxResolution]
  double max_distance = 0.5;  // samples are clamped to [-max_distance, max_distance], m, (0, 10]
  // Largest node count accepted, 1..2^26.
  int64_t max_nodes = int64_t{64} * 1024 * 1024;
  // Largest number of obstacles (primitives and octrees together), >= 0.
  int64_t max_obstacles = 100000;
  // Largest build work, in primitive-node evaluations (BuildWork), > 0: the default is about a
  // minute of one core, a bound against mistakes rather than a budget.
  double max_work = 1e10;

  static constexpr double kMinResolution = 0.001;  // m: finer has no use in a robot cell
  static constexpr double kMaxResolution = 10.0;   // m
  static constexpr double kMaxMaxDistance = 10.0;  // m
};

// A precomputed signed Euclidean distance field of the static obstacles on a regular grid of
// nodes p(i, j, k) = origin + resolution * (i, j, k), 0 <= i < dims.x() etc. (world frame, m).
// Values are positive outside obstacles and negative inside, clamped to +-max_distance.
// Queries interpolate trilinearly; points outside the grid box are clamped onto it (which never
// overestimates the distance to obstacles lying inside the box). Immutable; thread-safe to query.
class SignedDistanceField {
 public:
  // values: dims.prod() samples, index i + dims.x * (j + dims.y * k). Throws
  // std::invalid_argument for dims < 2 along an axis, a non-positive or non-finite resolution,
  // a non-finite origin, a wrong value count or a non-finite value.
  SignedDistanceField(const Eigen::Vector3d& origin, const Eigen::Vector3i& dims, double resolution,
                      std::vector<float> values);

  [[nodiscard]] const Eigen::Vector3d& origin() const { return origin_; }
  [[nodiscard]] const Eigen::Vector3i& dims() const { return dims_; }
  [[nodiscard]] double resolution() const { return resolution_; }
  [[nodiscard]] const std::vector<float>& values() const { return values_; }
  [[nodiscard]] Eigen::AlignedBox3d bounds() const {
    return Eigen::AlignedBox3d(
        origin_, origin_ + resolution_ * (dims_ - Eigen::Vector3i::Ones()).cast<double>());
  }
  [[nodiscard]] float NodeValue(int i, int j, int k) const {
    return values_[static_cast<size_t>(i) +
                   static_cast<size_t>(dims_.x()) *
                       (static_cast<size_t>(j) + static_cast<size_t>(dims_.y()) * k)];
  }
  [[nodiscard]] Eigen::Vector3d NodePosition(int i, int j, int k) const {
    return origin_ + resolution_ * Eigen::Vector3d(i, j, k);
  }
  // Largest change of the interpolated field across one cell: resolution * sqrt(3), m.
  [[nodiscard]] double cell_diagonal() const { return cell_diagonal_; }

  // Trilinearly interpolated signed distance at p_W (world, m), m.
  [[nodiscard]] double Distance(const Eigen::Vector3d& p_W) const {
    Cell c;
    Locate(p_W, c);
    return Interpolate(c);
  }

  // Distance(p_W) when it may lie below `threshold`; otherwise possibly just a lower bound of it
  // that is >= threshold (one sample instead of eight). For "is it closer than threshold" tests.
  [[nodiscard]] double DistanceBelow(const Eigen::Vector3d& p_W, double threshold) const {
    Cell c;
    Locate(p_W, c);
    const double coarse = coarse_[c.coarse];
    if (coarse >= threshold) return coarse;
    const double bound = values_[c.base] - cell_diagonal_;
    return bound >= threshold ? bound : Interpolate(c);
  }

  // DistanceBelow for n points at once: d[i] = DistanceBelow((x[i], y[i], z[i]), threshold[i])
  // (world, m), the cell lookups of the batch in one vectorisable pass. Allocation-free.
  void DistancesBelow(const double* x, const double* y, const double* z, const double* threshold,
                      int n, double* d) const;

  // As Distance, and the gradient of the interpolant (world frame, 1/1 = m/m) into *gradient_W.
  // On the clamped outside of the grid the gradient across the clamped axes is zero.
  [[nodiscard]] double DistanceAndGradient(const Eigen::Vector3d& p_W,
                                           Eigen::Vector3d* gradient_W) const;

  // A cheap lower bound of Distance(p_W): the sample at the cell's lower node minus one cell
  // diagonal (the sampled field is 1-Lipschitz), m.
  [[nodiscard]] double LowerBound(const Eigen::Vector3d& p_W) const {
    Cell c;
    Locate(p_W, c);
    return values_[c.base] - cell_diagonal_;
  }

  // Another lower bound of Distance(p_W), from a grid 4^3 times smaller (it stays in cache): the
  // smallest node value around the 4 x 4 x 4 cells holding p_W's cell, m. Looser than LowerBound
  // near obstacles, often tighter far from them; DistanceBelow tries it first.
  [[nodiscard]] double CoarseLowerBound(const Eigen::Vector3d& p_W) const {
    Cell c;
    Locate(p_W, c);
    return coarse_[c.coarse];
  }

 private:
  static constexpr int kCoarseShift = 2;  // coarse blocks of 2^2 = 4 cells per axis
  struct Cell {
    size_t base;
    size_t coarse;  // index of the cell's coarse block
    double fx, fy, fz;
  };
  void Locate(const Eigen::Vector3d& p_W, Cell& c) const {
    // max(0, min(u, max_u)) also maps NaN to 0 (std::min/max return their first argument when
    // the comparison is unordered), so the integer conversion below is always defined.
    const double ux =
        std::max(0.0, std::min((p_W.x() - origin_.x()) * inv_resolution_, max_u_.x()));
    const double uy =
        std::max(0.0, std::min((p_W.y() - origin_.y()) * inv_resolution_, max_u_.y()));
    const double uz =
        std::max(0.0, std::min((p_W.z() - origin_.z()) * inv_resolution_, max_u_.z()));
    const int i = std::min(static_cast<int>(ux), dims_.x() - 2);
    const int j = std::min(static_cast<int>(uy), dims_.y() - 2);
    const int k = std::min(static_cast<int>(uz), dims_.z() - 2);
    c.fx = ux - i;
    c.fy = uy - j;
    c.fz = uz - k;
    c.base = static_cast<size_t>(i) + sy_ * static_cast<size_t>(j) + sz_ * static_cast<size_t>(k);
    c.coarse = static_cast<size_t>(i >> kCoarseShift) +
               coarse_sy_ * static_cast<size_t>(j >> kCoarseShift) +
               coarse_sz_ * static_cast<size_t>(k >> kCoarseShift);
  }
  // In float, like the samples: the 1e-7 relative rounding is far below the grid's own error.
  double Interpolate(const Cell& c) const {
    const float* v = &values_[c.base];
    const float fx = static_cast<float>(c.fx);
    const float fy = static_cast<float>(c.fy);
    const float fz = static_cast<float>(c.fz);
    const float c00 = v[0] + fx * (v[1] - v[0]);
    const float c10 = v[sy_] + fx * (v[sy_ + 1] - v[sy_]);
    const float c01 = v[sz_] + fx * (v[sz_ + 1] - v[sz_]);
    const float c11 = v[sz_ + sy_] + fx * (v[sz_ + sy_ + 1] - v[sz_ + sy_]);
    const float c0 = c00 + fy * (c10 - c00);
    const float c1 = c01 + fy * (c11 - c01);
    return c0 + fz * (c1 - c0);
  }

  Eigen::Vector3d origin_;
  Eigen::Vector3i dims_;
  double resolution_;
  double inv_resolution_;
  double cell_diagonal_;
  Eigen::Vector3d max_u_;
  size_t sy_;  // index stride along y
  size_t sz_;  // index stride along z
  std::vector<float> values_;
  // Per coarse block of cells: the minimum of the nodes of its cells (less a float rounding
  // margin), index bi + coarse_sy_ * bj + coarse_sz_ * bk.
  std::vector<float> coarse_;
  size_t coarse_sy_ = 0;
  size_t coarse_sz_ = 0;
};

// An OctoMap file placed in the world (loaded when a field is built).
struct OctreeSource {
  std::string name;                                        // for messages
  std::string path;                                        // .bt or .ot file
  Eigen::Isometry3d X_WO = Eigen::Isometry3d::Identity();  // octree frame in the world
  // The file as the scene names it (relative to the scene's directory), for messages; "" = path.
  std::string file;
};

// The cost of building a field, in primitive-node evaluations: for every primitive the field
// nodes within max_distance of its box, plus for every octree kOctreeNodeWork per node within
// max_distance of its occupied leaves (an FCL query each). `octree_boxes` are the occupied-leaf
// boxes of the octrees (world, m). Counted in double: a hostile scene may exceed any integer.
[[nodiscard]] double BuildWork(const std::vector<Primitive>& primitives,
                               const std::vector<Eigen::AlignedBox3d>& octree_boxes,
                               const Eigen::AlignedBox3d& bounds,
                               const DistanceFieldParams& params);
// What one octree node query costs relative to one primitive evaluation (measured on FCL 0.7).
inline constexpr double kOctreeNodeWork = 200.0;

// Samples the exact signed distance of the union of `primitives` (the minimum of their exact
// signed distances; inside overlapping primitives this slightly underestimates the depth) and
// of `octrees` on a grid covering `bounds` (world, m, enlarged to whole cells). Octree distances
// come from FCL distance queries (nodes farther than max_distance from the occupied leaves'
// box skip the query); nodes inside occupied leaves get minus their Euclidean distance to the
// nearest free node less half a cell. An octree without occupied leaves contributes nothing.
// Throws std::invalid_argument for invalid params, an empty or non-finite box, an invalid
// primitive, an octree file that cannot be read or fails CheckOctreeFile, or a field beyond
// params' node, obstacle or work bounds (checked before any sampling), naming the offending item;
// foresight::Cancelled when `cancel` (may be null) reads true (polled between obstacles and node
// slices, so a build stops within milliseconds).
[[nodiscard]] SignedDistanceField BuildSignedDistanceField(
    const std::vector<Primitive>& primitives, const std::vector<OctreeSource>& octrees,
    const Eigen::AlignedBox3d& bounds, const DistanceFieldParams& params = {},
    const std::atomic<bool>* cancel = nullptr);

}  // namespace foresight::planning
