#include "core/occupancy/swept_volume.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/common/demand.h"
#include "core/motion/trajectory.h"

namespace foresight::occupancy {

namespace {

// Angle DoFs change by at most this much between two postures the refinement compares, so a
// surface point's straight-line displacement measures its arc well (and a full turn of a joint
// between two path postures cannot look like no motion at all).
constexpr double kMaxAngleStep = M_PI / 8.0;  // rad
// Refinement depth past which the interpolation parameter is below double resolution.
constexpr int kMaxRefineDepth = 60;

std::vector<uint64_t> BitsOf(const GridSpec& grid, const std::vector<int64_t>& indices) {
  std::vector<uint64_t> bits(static_cast<size_t>((grid.size() + 63) / 64), 0);
  for (const int64_t index : indices) {
    bits[static_cast<size_t>(index) >> 6] |= uint64_t{1} << (index & 63);
  }
  return bits;
}

void ValidateIndices(const GridSpec& grid, const std::vector<int64_t>& indices) {
  const int64_t n = grid.size();
  for (size_t k = 0; k < indices.size(); ++k) {
    const int64_t index = indices[k];
    if (index < 0 || index >= n) {
      throw std::invalid_argument("SweptVolume: index " + std::to_string(index) + " at position " +
                                  std::to_string(k) + " is outside the grid [0, " +
                                  std::to_string(n) + ")");
    }
    if (k > 0 && index <= indices[k - 1]) {
      throw std::invalid_argument(
          "SweptVolume: indices must be strictly increasing, but position " + std::to_string(k) +
          " holds " + std::to_string(index) + " after " + std::to_string(indices[k - 1]));
    }
  }
}

// The body model enforces its own lower bound on the step (it limits the point count).
void ValidateSurfaceStep(const char* who, double step) {
  if (!(std::isfinite(step) && step > 0.0)) {
    throw std::invalid_argument(std::string(who) + ": surface_step must be finite and > 0 m, got " +
                                std::to_string(step));
  }
}

// Marks voxels of one grid in a byte per voxel; allocation only at construction.
class VoxelMarker {
 public:
  explicit VoxelMarker(const GridSpec& grid)
      : grid_(grid), mask_(static_cast<size_t>(grid.size()), 0) {}

  void MarkPoints(const Eigen::Matrix3Xd& points_W) {
    // A local copy: the byte stores below could alias a member, which would make the compiler
    // reload the grid for every point.
    const GridSpec grid = grid_;
    const double inv_voxel_size = 1.0 / grid.voxel_size;
    const double* p = points_W.data();
    uint8_t* mask = mask_.data();
    for (Eigen::Index c = 0; c < points_W.cols(); ++c, p += 3) {
      const int64_t index = grid.IndexOf(p[0], p[1], p[2], inv_voxel_size);
      if (index >= 0) mask[index] = 1;
    }
  }

  // Voxels whose centre is within `radius` of a point.
  void MarkAround(const Eigen::Matrix3Xd& points_W, double radius) {
    const double r2 = radius * radius;
    for (Eigen::Index c = 0; c < points_W.cols(); ++c) {
      const Eigen::Vector3d p = points_W.col(c);
      MarkBox(p - Eigen::Vector3d::Constant(radius), p + Eigen::Vector3d::Constant(radius),
              [&](const Eigen::Vector3d& centre) { return (centre - p).squaredNorm() <= r2; });
    }
  }

  // Voxels whose centre lies inside the capsule.
  void MarkCapsule(const motion::Capsule& capsule) {
    const Eigen::Vector3d ab = capsule.b - capsule.a;
    const double ab2 = ab.squaredNorm();
    const double r2 = capsule.radius * capsule.radius;
    const Eigen::Vector3d r = Eigen::Vector3d::Constant(capsule.radius);
    MarkBox(capsule.a.cwiseMin(capsule.b) - r, capsule.a.cwiseMax(capsule.b) + r,
            [&](const Eigen::Vector3d& centre) {
              const double t =
                  ab2 > 0.0 ? std::clamp((centre - capsule.a).dot(ab) / ab2, 0.0, 1.0) : 0.0;
              return (capsule.a + t * ab - centre).squaredNorm() <= r2;
            });
  }

  // The members, strictly increasing.
  std::vector<int64_t> Indices() const {
    std::vector<int64_t> indices;
    for (size_t i = 0; i < mask_.size(); ++i) {
      if (mask_[i]) indices.push_back(static_cast<int64_t>(i));
    }
    return indices;
  }

 private:
  // Marks the voxels in the box [lo, hi] (world, m) for which inside(centre) holds.
  template <typename Inside>
  void MarkBox(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, const Inside& inside) {
    int first[3];
    int last[3];
    for (int d = 0; d < 3; ++d) {
      // Voxel centres at origin + (i + 0.5) * size; the range of i whose centre is in [lo, hi].
      const double a = std::ceil((lo(d) - grid_.origin(d)) / grid_.voxel_size - 0.5);
      const double b = std::floor((hi(d) - grid_.origin(d)) / grid_.voxel_size - 0.5);
      const double a_clamped = std::max(a, 0.0);
      const double b_clamped = std::min(b, static_cast<double>(grid_.dims(d) - 1));
      if (!(a_clamped <= b_clamped)) return;
      first[d] = static_cast<int>(a_clamped);
      last[d] = static_cast<int>(b_clamped);
    }
    const int64_t nx = grid_.dims.x();
    const int64_t nxy = nx * grid_.dims.y();
    for (int k = first[2]; k <= last[2]; ++k) {
      for (int j = first[1]; j <= last[1]; ++j) {
        for (int i = first[0]; i <= last[0]; ++i) {
          const Eigen::Vector3d centre =
              grid_.origin + grid_.voxel_size * Eigen::Vector3d(i + 0.5, j + 0.5, k + 0.5);
          if (inside(centre)) mask_[static_cast<size_t>(i + nx * j + nxy * k)] = 1;
        }
      }
    }
  }

  const GridSpec& grid_;
  std::vector<uint8_t> mask_;
};

double MaxDisplacement(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
  FORESIGHT_DEMAND(a.cols() == b.cols());
  const double* pa = a.data();
  const double* pb = b.data();
  double max2 = 0.0;
  for (Eigen::Index c = 0; c < a.cols(); ++c, pa += 3, pb += 3) {
    const double dx = pb[0] - pa[0];
    const double dy = pb[1] - pa[1];
    const double dz = pb[2] - pa[2];
    max2 = std::max(max2, dx * dx + dy * dy + dz * dz);
  }
  return std::sqrt(max2);
}

// Samples the body along a path, marking voxels, and subdivides until consecutive samples are
// close enough. Point sets are ~100 kB each, so they live in slots kept for the whole run (one
// pair per refinement depth) rather than in locals allocated and freed on every split.
class PathSampler {
 public:
  PathSampler(const motion::HumanModel& model, const SweptVolumeParams& params, double delta,
              VoxelMarker* marker)
      : model_(model),
        params_(params),
        delta_(delta),
        marker_(marker),
        slots_(kMaxRefineDepth + 1) {}

  // The points at q, marked, in *points_W.
  void Sample(const Eigen::VectorXd& q, Eigen::Matrix3Xd* points_W) {
    if (++samples_ > params_.max_samples) {
      throw std::invalid_argument("ComputeSweptVolume: the path needs more than max_samples = " +
                                  std::to_string(params_.max_samples) +
                                  " postures to keep surface points within " +
                                  std::to_string(delta_) + " m of each other (segment " +
                                  std::to_string(segment_) + " jumps too far)");
    }
    *points_W = model_.SurfacePoints(q, params_.surface_step);
    marker_->MarkPoints(*points_W);
    if (params_.fill_interior) {
      for (const motion::Capsule& capsule : model_.Capsules(q)) marker_->MarkCapsule(capsule);
    }
  }

  // Samples the open interval (qa, qb) until no surface point moves more than delta between
  // consecutive samples; pa and pb are the (already marked) surface points at its ends.
  void Refine(const Eigen::VectorXd& qa, const Eigen::Matrix3Xd& pa, const Eigen::VectorXd& qb,
              const Eigen::Matrix3Xd& pb, int depth) {
    const double d = MaxDisplacement(pa, pb);
    if (d <= delta_) return;
    if (std::isnan(d)) {  // only from absurd postures (coordinates near the double range)
      throw std::invalid_argument("ComputeSweptVolume: surface points along path segment " +
                                  std::to_string(segment_) + " are not finite");
    }
    // Splitting into ceil(d / delta) even pieces meets the bound in one go where points move
    // nearly straight; pieces that still move too far are split again.
    const int pieces = static_cast<int>(std::min(std::ceil(d / delta_), 1024.0));
    Split(qa, pa, qb, pb, std::max(pieces, 2), depth);
  }

  // Splits [qa, qb] into `pieces` even pieces, samples the interior ends and refines each piece.
  void Split(const Eigen::VectorXd& qa, const Eigen::Matrix3Xd& pa, const Eigen::VectorXd& qb,
             const Eigen::Matrix3Xd& pb, int pieces, int depth) {
    if (depth >= kMaxRefineDepth) {
      throw std::invalid_argument(
          "ComputeSweptVolume: surface points do not converge when "
          "path segment " +
          std::to_string(segment_) + " is subdivided");
    }
    Slot& slot = slots_[static_cast<size_t>(depth)];
    const Eigen::VectorXd* q_prev = &qa;
    const Eigen::Matrix3Xd* p_prev = &pa;
    for (int i = 1; i < pieces; ++i) {
      Eigen::VectorXd& q = slot.q[i % 2];
      Eigen::Matrix3Xd& p = slot.p[i % 2];
      const double s = static_cast<double>(i) / pieces;
      q = (1.0 - s) * qa + s * qb;
      Sample(q, &p);
      Refine(*q_prev, *p_prev, q, p, depth + 1);
      q_prev = &q;
      p_prev = &p;
    }
    Refine(*q_prev, *p_prev, qb, pb, depth + 1);
  }

  void set_segment(int segment) { segment_ = segment; }

 private:
  struct Slot {
    Eigen::VectorXd q[2];
    Eigen::Matrix3Xd p[2];
  };

  const motion::HumanModel& model_;
  const SweptVolumeParams& params_;
  const double delta_;
  VoxelMarker* marker_;
  std::vector<Slot> slots_;  // one per depth; never resized, so references stay valid
  int samples_ = 0;
  int segment_ = 0;
};

}  // namespace

SweptVolume::SweptVolume(const GridSpec& grid) : grid_(grid) {
  grid_.Validate();
  bits_.assign(static_cast<size_t>((grid_.size() + 63) / 64), 0);
}

SweptVolume::SweptVolume(const GridSpec& grid, std::vector<int64_t> sorted_indices)
    : grid_(grid), indices_(std::move(sorted_indices)) {
  grid_.Validate();
  ValidateIndices(grid_, indices_);
  bits_ = BitsOf(grid_, indices_);
}

double SweptVolume::volume() const {
  return static_cast<double>(size()) * grid_.voxel_size * grid_.voxel_size * grid_.voxel_size;
}

SweptVolume ComputeSweptVolume(const motion::HumanModel& model,
                               const Eigen::Ref<const Eigen::MatrixXd>& q_path,
                               const GridSpec& grid, const SweptVolumeParams& params) {
  grid.Validate();
  ValidateSurfaceStep("ComputeSweptVolume", params.surface_step);
  if (!(std::isfinite(params.max_point_displacement) && params.max_point_displacement >= 0.0)) {
    throw std::invalid_argument(
        "ComputeSweptVolume: max_point_displacement must be finite and >= 0 m, got " +
        std::to_string(params.max_point_displacement));
  }
  if (params.max_samples < 1) {
    throw std::invalid_argument("ComputeSweptVolume: max_samples must be >= 1, got " +
                                std::to_string(params.max_samples));
  }
  if (q_path.rows() != motion::kHumanDof || q_path.cols() < 1) {
    throw std::invalid_argument("ComputeSweptVolume: q_path must be " +
                                std::to_string(motion::kHumanDof) +
                                " x M with M >= 1 postures, got " + std::to_string(q_path.rows()) +
                                " x " + std::to_string(q_path.cols()));
  }
  for (Eigen::Index c = 0; c < q_path.cols(); ++c) {
    for (Eigen::Index r = 0; r < q_path.rows(); ++r) {
      if (!std::isfinite(q_path(r, c))) {
        throw std::invalid_argument("ComputeSweptVolume: q_path(" + std::to_string(r) + ", " +
                                    std::to_string(c) + ") = " + std::to_string(q_path(r, c)) +
                                    " is not finite");
      }
    }
  }
  const double delta =
      params.max_point_displacement > 0.0 ? params.max_point_displacement : 0.5 * grid.voxel_size;

  VoxelMarker marker(grid);
  PathSampler sampler(model, params, delta, &marker);
  Eigen::VectorXd q[2];
  Eigen::Matrix3Xd p[2];
  q[0] = q_path.col(0);
  sampler.Sample(q[0], &p[0]);
  int last = 0;  // slot of the last sampled posture
  for (Eigen::Index c = 1; c < q_path.cols(); ++c) {
    const int next = 1 - last;
    q[next] = q_path.col(c);
    // Recordings repeat postures (a short take stretched to 100 samples); a repeat adds nothing.
    if (q[next] == q[last]) continue;
    sampler.set_segment(static_cast<int>(c - 1));
    sampler.Sample(q[next], &p[next]);
    double max_turn = 0.0;
    for (int dof = 0; dof < motion::kHumanDof; ++dof) {
      if (motion::IsAngleDof(dof)) {
        max_turn = std::max(max_turn, std::abs(q[next](dof) - q[last](dof)));
      }
    }
    // Clamped so that a wild turn reaches the max_samples check instead of overflowing an int.
    const int pieces =
        static_cast<int>(std::min(std::ceil(max_turn / kMaxAngleStep), params.max_samples + 1.0));
    if (pieces > 1) {
      sampler.Split(q[last], p[last], q[next], p[next], pieces, 0);
    } else {
      sampler.Refine(q[last], p[last], q[next], p[next], 0);
    }
    last = next;
  }
  return SweptVolume(grid, marker.Indices());
}

SweptVolume CurrentOccupancy(const motion::HumanModel& model,
                             const Eigen::Ref<const Eigen::VectorXd>& q, const GridSpec& grid,
                             const CurrentOccupancyParams& params) {
  grid.Validate();
  ValidateSurfaceStep("CurrentOccupancy", params.surface_step);
  if (!(std::isfinite(params.dilation_radius) && params.dilation_radius >= 0.0)) {
    throw std::invalid_argument(
        "CurrentOccupancy: dilation_radius must be finite and >= 0 m, got " +
        std::to_string(params.dilation_radius));
  }
  if (q.size() != motion::kHumanDof || !q.allFinite()) {
    throw std::invalid_argument("CurrentOccupancy: q must hold " +
                                std::to_string(motion::kHumanDof) + " finite values, got " +
                                std::to_string(q.size()) +
                                (q.allFinite() ? "" : " with a non-finite one"));
  }
  VoxelMarker marker(grid);
  const Eigen::Matrix3Xd points_W = model.SurfacePoints(q, params.surface_step);
  marker.MarkPoints(points_W);
  if (params.dilation_radius > 0.0) marker.MarkAround(points_W, params.dilation_radius);
  if (params.fill_interior) {
    for (const motion::Capsule& capsule : model.Capsules(q)) marker.MarkCapsule(capsule);
  }
  return SweptVolume(grid, marker.Indices());
}

}  // namespace foresight::occupancy
