#include "core/planning/signed_distance_field.h"

#include <algorithm>
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "core/common/demand.h"
#include "core/planning/fcl_distance.h"

namespace foresight::planning {
namespace {

constexpr int64_t kMaxNodes = int64_t{64} * 1024 * 1024;

// Node index range [lo, hi] (inclusive) covering a world box; empty when lo > hi on an axis.
struct NodeRange {
  Eigen::Vector3i lo, hi;
};

NodeRange RangeOf(const Eigen::AlignedBox3d& box_W, const Eigen::Vector3d& origin,
                  const Eigen::Vector3i& dims, double resolution) {
  NodeRange r;
  for (int a = 0; a < 3; ++a) {
    const double lo = std::floor((box_W.min()[a] - origin[a]) / resolution);
    const double hi = std::ceil((box_W.max()[a] - origin[a]) / resolution);
    r.lo[a] = static_cast<int>(std::clamp(lo, 0.0, static_cast<double>(dims[a] - 1)));
    r.hi[a] = static_cast<int>(std::clamp(hi, -1.0, static_cast<double>(dims[a] - 1)));
    if (hi < 0.0 || lo > dims[a] - 1) r.hi[a] = r.lo[a] - 1;
  }
  return r;
}

// World box of a primitive.
Eigen::AlignedBox3d PrimitiveBox(const Primitive& p) {
  Eigen::Vector3d half = Eigen::Vector3d::Zero();
  switch (p.type) {
    case ShapeType::kBox:
      half = 0.5 * p.size;
      break;
    case ShapeType::kCylinder:
      half = Eigen::Vector3d(p.radius, p.radius, 0.5 * p.length);
      break;
    case ShapeType::kSphere:
      half = Eigen::Vector3d::Constant(p.radius);
      break;
  }
  const Eigen::Vector3d extent = p.X_WS.linear().cwiseAbs() * half;
  const Eigen::Vector3d c = p.X_WS.translation();
  return Eigen::AlignedBox3d(c - extent, c + extent);
}

// One pass of the 1-D squared Euclidean distance transform (Felzenszwalb & Huttenlocher) over n
// samples f[i * stride] in place; v, z are scratch of size n and n + 1.
void DistanceTransform1d(double* f, int n, size_t stride, std::vector<double>& g,
                         std::vector<int>& v, std::vector<double>& z) {
  constexpr double kBig = std::numeric_limits<double>::max();
  for (int i = 0; i < n; ++i) g[i] = f[i * stride];
  int k = 0;
  v[0] = 0;
  z[0] = -kBig;
  z[1] = kBig;
  const auto intersect = [&g](int q, int p) {
    return ((g[q] + double(q) * q) - (g[p] + double(p) * p)) / (2.0 * q - 2.0 * p);
  };
  for (int q = 1; q < n; ++q) {
    double s = intersect(q, v[k]);
    while (s <= z[k]) {  // z[0] = -max: never passes k = 0
      --k;
      s = intersect(q, v[k]);
    }
    ++k;
    v[k] = q;
    z[k] = s;
    z[k + 1] = kBig;
  }
  k = 0;
  for (int q = 0; q < n; ++q) {
    while (z[k + 1] < q) ++k;
    const double d = double(q) - v[k];
    f[q * stride] = d * d + g[v[k]];
  }
}

}  // namespace

SignedDistanceField::SignedDistanceField(const Eigen::Vector3d& origin, const Eigen::Vector3i& dims,
                                         double resolution, std::vector<float> values)
    : origin_(origin), dims_(dims), resolution_(resolution), values_(std::move(values)) {
  std::ostringstream msg;
  if (!origin.allFinite()) {
    msg << "SignedDistanceField: origin must be finite, got [" << origin.transpose() << "]";
  } else if (dims.minCoeff() < 2) {
    msg << "SignedDistanceField: need at least 2 nodes per axis, got [" << dims.transpose() << "]";
  } else if (!(resolution > 0.0 && std::isfinite(resolution))) {
    msg << "SignedDistanceField: resolution must be positive and finite, got " << resolution;
  } else if (int64_t{dims.x()} * dims.y() * dims.z() != static_cast<int64_t>(values_.size())) {
    msg << "SignedDistanceField: " << values_.size() << " values for dims [" << dims.transpose()
        << "]";
  } else if (values_.size() > static_cast<size_t>(std::numeric_limits<int32_t>::max())) {
    msg << "SignedDistanceField: " << values_.size() << " nodes exceed 2^31 - 1";
  } else {
    for (size_t i = 0; i < values_.size(); ++i) {
      if (!std::isfinite(values_[i])) {
        msg << "SignedDistanceField: value " << i << " is not finite (" << values_[i] << ")";
        break;
      }
    }
  }
  if (!msg.str().empty()) throw std::invalid_argument(msg.str());
  inv_resolution_ = 1.0 / resolution_;
  cell_diagonal_ = resolution_ * std::sqrt(3.0);
  max_u_ = (dims_ - Eigen::Vector3i::Ones()).cast<double>();
  sy_ = static_cast<size_t>(dims_.x());
  sz_ = static_cast<size_t>(dims_.x()) * static_cast<size_t>(dims_.y());

  // Coarse blocks cover the cells 0..dims-2 of each axis, kCoarse cells per block; a block's
  // value is the minimum of every node of its cells, which bounds the trilinear interpolant
  // anywhere in them from below. The margin covers the float rounding of Interpolate.
  constexpr int kCoarse = 1 << kCoarseShift;
  Eigen::Vector3i blocks;
  for (int a = 0; a < 3; ++a) blocks[a] = ((dims_[a] - 2) >> kCoarseShift) + 1;
  coarse_sy_ = static_cast<size_t>(blocks.x());
  coarse_sz_ = static_cast<size_t>(blocks.x()) * static_cast<size_t>(blocks.y());
  coarse_.assign(coarse_sz_ * static_cast<size_t>(blocks.z()), 0.0f);
  for (int bk = 0; bk < blocks.z(); ++bk) {
    for (int bj = 0; bj < blocks.y(); ++bj) {
      for (int bi = 0; bi < blocks.x(); ++bi) {
        float lowest = std::numeric_limits<float>::infinity();
        for (int k = bk * kCoarse; k <= std::min((bk + 1) * kCoarse, dims_.z() - 1); ++k) {
          for (int j = bj * kCoarse; j <= std::min((bj + 1) * kCoarse, dims_.y() - 1); ++j) {
            for (int i = bi * kCoarse; i <= std::min((bi + 1) * kCoarse, dims_.x() - 1); ++i) {
              lowest = std::min(lowest, NodeValue(i, j, k));
            }
          }
        }
        const float margin = 1e-5f * (1.0f + std::abs(lowest));
        coarse_[bi + coarse_sy_ * bj + coarse_sz_ * bk] = lowest - margin;
      }
    }
  }
}

void SignedDistanceField::DistancesBelow(const double* x, const double* y, const double* z,
                                         const double* threshold, int n, double* d) const {
  constexpr int kBlock = 32;
  std::array<int32_t, kBlock> base;  // node count < 2^31 (checked in the constructor)
  std::array<int32_t, kBlock> coarse;
  std::array<double, kBlock> fx, fy, fz;
  const int32_t max_i = dims_.x() - 2;
  const int32_t max_j = dims_.y() - 2;
  const int32_t max_k = dims_.z() - 2;
  const int32_t sy = static_cast<int32_t>(sy_);
  const int32_t sz = static_cast<int32_t>(sz_);
  const int32_t coarse_sy = static_cast<int32_t>(coarse_sy_);
  const int32_t coarse_sz = static_cast<int32_t>(coarse_sz_);
  for (int b0 = 0; b0 < n; b0 += kBlock) {
    const int m = std::min(kBlock, n - b0);
    // Locate() for the block, written without branches.
    for (int i = 0; i < m; ++i) {
      const double ux =
          std::max(0.0, std::min((x[b0 + i] - origin_.x()) * inv_resolution_, max_u_.x()));
      const double uy =
          std::max(0.0, std::min((y[b0 + i] - origin_.y()) * inv_resolution_, max_u_.y()));
      const double uz =
          std::max(0.0, std::min((z[b0 + i] - origin_.z()) * inv_resolution_, max_u_.z()));
      const int32_t ci = std::min(static_cast<int32_t>(ux), max_i);
      const int32_t cj = std::min(static_cast<int32_t>(uy), max_j);
      const int32_t ck = std::min(static_cast<int32_t>(uz), max_k);
      fx[i] = ux - ci;
      fy[i] = uy - cj;
      fz[i] = uz - ck;
      base[i] = ci + sy * cj + sz * ck;
      coarse[i] = (ci >> kCoarseShift) + coarse_sy * (cj >> kCoarseShift) +
                  coarse_sz * (ck >> kCoarseShift);
    }
    // As DistanceBelow: the cached coarse bound, then the node bound, then the interpolation.
    for (int i = 0; i < m; ++i) {
      const double t = threshold[b0 + i];
      const double rough = coarse_[static_cast<size_t>(coarse[i])];
      if (rough >= t) {
        d[b0 + i] = rough;
        continue;
      }
      const size_t node = static_cast<size_t>(base[i]);
      const double bound = values_[node] - cell_diagonal_;
      d[b0 + i] = bound >= t ? bound : Interpolate(Cell{node, 0, fx[i], fy[i], fz[i]});
    }
  }
}

double SignedDistanceField::DistanceAndGradient(const Eigen::Vector3d& p_W,
                                                Eigen::Vector3d* gradient_W) const {
  FORESIGHT_DEMAND(gradient_W != nullptr);
  Cell c;
  Locate(p_W, c);
  const float* v = &values_[c.base];
  const double v000 = v[0], v100 = v[1], v010 = v[sy_], v110 = v[sy_ + 1];
  const double v001 = v[sz_], v101 = v[sz_ + 1], v011 = v[sz_ + sy_], v111 = v[sz_ + sy_ + 1];
  const double fx = c.fx, fy = c.fy, fz = c.fz;
  const double c00 = v000 + fx * (v100 - v000);
  const double c10 = v010 + fx * (v110 - v010);
  const double c01 = v001 + fx * (v101 - v001);
  const double c11 = v011 + fx * (v111 - v011);
  const double c0 = c00 + fy * (c10 - c00);
  const double c1 = c01 + fy * (c11 - c01);
  const double d = c0 + fz * (c1 - c0);

  const double dx = ((v100 - v000) * (1 - fy) * (1 - fz) + (v110 - v010) * fy * (1 - fz) +
                     (v101 - v001) * (1 - fy) * fz + (v111 - v011) * fy * fz);
  const double dy = (c10 - c00) * (1 - fz) + (c11 - c01) * fz;
  const double dz = c1 - c0;
  Eigen::Vector3d g(dx, dy, dz);
  g *= inv_resolution_;
  // Along an axis where p_W lies outside the grid the interpolant is clamped, i.e. constant.
  for (int a = 0; a < 3; ++a) {
    const double u = (p_W[a] - origin_[a]) * inv_resolution_;
    if (!(u >= 0.0 && u <= max_u_[a])) g[a] = 0.0;
  }
  *gradient_W = g;
  return d;
}

double BuildWork(const std::vector<Primitive>& primitives,
                 const std::vector<Eigen::AlignedBox3d>& octree_boxes,
                 const Eigen::AlignedBox3d& bounds, const DistanceFieldParams& params) {
  // An upper bound of the nodes of `box` grown by max_distance and clipped to the field.
  const auto window = [&](Eigen::AlignedBox3d box) {
    box.min() -= Eigen::Vector3d::Constant(params.max_distance);
    box.max() += Eigen::Vector3d::Constant(params.max_distance);
    const Eigen::AlignedBox3d clipped = box.intersection(bounds);
    if (clipped.isEmpty()) return 0.0;
    double nodes = 1.0;
    for (int a = 0; a < 3; ++a) nodes *= std::floor(clipped.sizes()[a] / params.resolution) + 2.0;
    return nodes;
  };
  double work = 0.0;
  for (const Primitive& p : primitives) work += window(PrimitiveBox(p));
  for (const Eigen::AlignedBox3d& box : octree_boxes) {
    if (!box.isEmpty()) work += kOctreeNodeWork * window(box);
  }
  return work;
}

SignedDistanceField BuildSignedDistanceField(const std::vector<Primitive>& primitives,
                                             const std::vector<OctreeSource>& octrees,
                                             const Eigen::AlignedBox3d& bounds,
                                             const DistanceFieldParams& params,
                                             const std::atomic<bool>* cancel) {
  const auto poll = [cancel] { ThrowIfCancelled(cancel, "distance field build"); };
  {
    std::ostringstream msg;
    if (!(params.resolution >= DistanceFieldParams::kMinResolution &&
          params.resolution <= DistanceFieldParams::kMaxResolution)) {
      msg << "distance field: resolution must be in [" << DistanceFieldParams::kMinResolution
          << ", " << DistanceFieldParams::kMaxResolution << "] m, got " << params.resolution;
    } else if (!(params.max_distance > 0.0 &&
                 params.max_distance <= DistanceFieldParams::kMaxMaxDistance)) {
      msg << "distance field: max_distance must be in (0, " << DistanceFieldParams::kMaxMaxDistance
          << "] m, got " << params.max_distance;
    } else if (params.max_nodes < 1 || params.max_obstacles < 0 || !(params.max_work > 0.0)) {
      msg << "distance field: max_nodes must be >= 1, max_obstacles >= 0 and max_work > 0";
    } else if (!bounds.min().allFinite() || !bounds.max().allFinite() || bounds.isEmpty()) {
      msg << "distance field: bounds must be a finite non-empty box, got min ["
          << bounds.min().transpose() << "] max [" << bounds.max().transpose() << "]";
    } else if (static_cast<int64_t>(primitives.size() + octrees.size()) > params.max_obstacles) {
      msg << "distance field: " << primitives.size() + octrees.size()
          << " obstacles exceed the limit of " << params.max_obstacles;
    }
    if (!msg.str().empty()) throw std::invalid_argument(msg.str());
  }
  for (const Primitive& p : primitives) ValidatePrimitive(p);

  const double res = params.resolution;
  const Eigen::Vector3d& origin = bounds.min();
  // Node counts in double first: a box of 1e12 m at 1 m overflows any int.
  Eigen::Vector3d counts;
  for (int a = 0; a < 3; ++a) {
    counts[a] = std::max(2.0, std::ceil(bounds.sizes()[a] / res - 1e-9) + 1.0);
  }
  const int64_t max_nodes = std::min(kMaxNodes, params.max_nodes);
  if (counts.prod() > static_cast<double>(max_nodes)) {
    std::ostringstream msg;
    msg.precision(4);
    msg << "distance field: " << counts.prod() << " nodes (" << counts.x() << " x " << counts.y()
        << " x " << counts.z() << ") exceed the limit of " << max_nodes
        << "; raise the resolution or shrink the bounds";
    throw std::invalid_argument(msg.str());
  }
  const Eigen::Vector3i dims = counts.cast<int>();
  const int64_t count = int64_t{dims.x()} * dims.y() * dims.z();

  // Every octree is read (and checked) before any work, so that the work bound sees them all.
  std::vector<std::unique_ptr<OctreeDistance>> trees;
  std::vector<Eigen::AlignedBox3d> tree_boxes;
  for (const OctreeSource& source : octrees) {
    poll();
    trees.push_back(std::make_unique<OctreeDistance>(source.path, source.X_WO, source.file));
    tree_boxes.push_back(trees.back()->occupied_bounds_W());
  }
  const Eigen::AlignedBox3d grid_box(
      origin, origin + res * (dims - Eigen::Vector3i::Ones()).cast<double>());
  const double work = BuildWork(primitives, tree_boxes, grid_box, params);
  if (work > params.max_work) {
    std::ostringstream msg;
    msg.precision(3);
    msg << "distance field: building it takes about " << work
        << " primitive-node evaluations, more than the limit of " << params.max_work
        << "; use fewer or smaller obstacles, a coarser resolution or a smaller max_distance";
    throw std::invalid_argument(msg.str());
  }

  const float far = static_cast<float>(params.max_distance);
  std::vector<float> values(static_cast<size_t>(count), far);
  const size_t sy = static_cast<size_t>(dims.x());
  const size_t sz = sy * static_cast<size_t>(dims.y());
  const auto node = [&](int i, int j, int k) -> Eigen::Vector3d {
    return origin + res * Eigen::Vector3d(i, j, k);
  };

  for (const Primitive& p : primitives) {
    poll();
    Eigen::AlignedBox3d box = PrimitiveBox(p);
    box.min() -= Eigen::Vector3d::Constant(params.max_distance);
    box.max() += Eigen::Vector3d::Constant(params.max_distance);
    const NodeRange r = RangeOf(box, origin, dims, res);
    for (int k = r.lo.z(); k <= r.hi.z(); ++k) {
      poll();
      for (int j = r.lo.y(); j <= r.hi.y(); ++j) {
        for (int i = r.lo.x(); i <= r.hi.x(); ++i) {
          float& v = values[i + sy * j + sz * k];
          v = std::min(v, static_cast<float>(SignedDistance(p, node(i, j, k))));
        }
      }
    }
  }

  for (const std::unique_ptr<OctreeDistance>& held : trees) {
    const OctreeDistance& tree = *held;
    if (tree.empty()) continue;
    Eigen::AlignedBox3d box = tree.occupied_bounds_W();
    box.min() -= Eigen::Vector3d::Constant(params.max_distance);
    box.max() += Eigen::Vector3d::Constant(params.max_distance);
    const NodeRange r = RangeOf(box, origin, dims, res);
    const Eigen::Vector3i n = (r.hi - r.lo + Eigen::Vector3i::Ones()).cwiseMax(0);
    if (n.minCoeff() == 0) continue;
    // Squared distance (in node units) to the nearest free node; 0 on free nodes.
    const size_t ny = static_cast<size_t>(n.x());
    const size_t nz = ny * static_cast<size_t>(n.y());
    std::vector<double> inside(nz * static_cast<size_t>(n.z()), 0.0);
    bool any_inside = false;
    for (int k = 0; k < n.z(); ++k) {
      poll();
      for (int j = 0; j < n.y(); ++j) {
        for (int i = 0; i < n.x(); ++i) {
          const Eigen::Vector3d p = node(r.lo.x() + i, r.lo.y() + j, r.lo.z() + k);
          float& v = values[(r.lo.x() + i) + sy * (r.lo.y() + j) + sz * (r.lo.z() + k)];
          if (tree.IsOccupied(p)) {
            inside[i + ny * j + nz * k] = 1e20;
            any_inside = true;
          } else {
            v = std::min(v, static_cast<float>(std::min(tree.Distance(p), params.max_distance)));
          }
        }
      }
    }
    if (!any_inside) continue;
    const int longest = n.maxCoeff();
    std::vector<double> g(longest), z(longest + 1);
    std::vector<int> vv(longest);
    for (int k = 0; k < n.z(); ++k)
      for (int j = 0; j < n.y(); ++j)
        DistanceTransform1d(&inside[ny * j + nz * k], n.x(), 1, g, vv, z);
    for (int k = 0; k < n.z(); ++k)
      for (int i = 0; i < n.x(); ++i) DistanceTransform1d(&inside[i + nz * k], n.y(), ny, g, vv, z);
    for (int j = 0; j < n.y(); ++j)
      for (int i = 0; i < n.x(); ++i) DistanceTransform1d(&inside[i + ny * j], n.z(), nz, g, vv, z);
    for (int k = 0; k < n.z(); ++k) {
      for (int j = 0; j < n.y(); ++j) {
        for (int i = 0; i < n.x(); ++i) {
          const double d2 = inside[i + ny * j + nz * k];
          if (d2 <= 0.0) continue;
          // No free node in the whole window: the obstacle fills it; use the deepest value.
          const double depth = d2 >= 1e19 ? params.max_distance : std::sqrt(d2) * res - 0.5 * res;
          float& v = values[(r.lo.x() + i) + sy * (r.lo.y() + j) + sz * (r.lo.z() + k)];
          v = std::min(v, static_cast<float>(-std::min(depth, params.max_distance)));
        }
      }
    }
  }

  for (float& v : values) v = std::clamp(v, -far, far);
  return SignedDistanceField(origin, dims, res, std::move(values));
}

}  // namespace foresight::planning
