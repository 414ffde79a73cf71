#include "core/planning/sphere_cover.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <queue>
#include <set>
#include <sstream>
#include <stdexcept>
#include <unordered_map>
#include <utility>

namespace foresight::planning {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();

// Surface samples per shape beyond which the sample spacing grows (and the cover's spheres shrink
// by the spacing): keeps the cover of a shape large next to the tolerance to a fraction of a
// second.
constexpr double kMaxSurfaceSamples = 60000.0;
// Interior candidate centres on the grid, at most.
constexpr double kMaxGridCandidates = 3000.0;

[[noreturn]] void Fail(const LinkShape& shape, const std::string& what) {
  throw std::invalid_argument((shape.source.empty() ? std::string("shape") : shape.source) + ": " +
                              what);
}

bool PositiveFinite(double v) { return v > 0.0 && std::isfinite(v); }

// Triangles bucketed on a uniform grid over the mesh's box, for nearest-triangle distances and
// ray parity tests in about O(1) triangles per query.
class MeshIndex {
 public:
  explicit MeshIndex(const TriangleMesh& mesh) : mesh_(mesh) {
    lo_ = mesh.vertices.rowwise().minCoeff();
    hi_ = mesh.vertices.rowwise().maxCoeff();
    const Eigen::Vector3d extent = (hi_ - lo_).cwiseMax(1e-9);
    const double cells = std::clamp(static_cast<double>(mesh.triangles.cols()) / 4.0, 1.0, 32768.0);
    const double cell = std::cbrt(extent.prod() / cells);
    for (int a = 0; a < 3; ++a) {
      dims_[a] = std::clamp(static_cast<int>(std::ceil(extent[a] / std::max(cell, 1e-9))), 1, 48);
      size_[a] = extent[a] / dims_[a];
    }
    buckets_.resize(static_cast<size_t>(dims_[0]) * dims_[1] * dims_[2]);
    for (Eigen::Index t = 0; t < mesh.triangles.cols(); ++t) {
      Eigen::Vector3d tlo = Vertex(t, 0).cwiseMin(Vertex(t, 1)).cwiseMin(Vertex(t, 2));
      Eigen::Vector3d thi = Vertex(t, 0).cwiseMax(Vertex(t, 1)).cwiseMax(Vertex(t, 2));
      const Eigen::Vector3i a = Cell(tlo);
      const Eigen::Vector3i b = Cell(thi);
      for (int k = a.z(); k <= b.z(); ++k) {
        for (int j = a.y(); j <= b.y(); ++j) {
          for (int i = a.x(); i <= b.x(); ++i)
            buckets_[Index(i, j, k)].push_back(static_cast<int>(t));
        }
      }
    }
  }

  // Distance from p to the nearest triangle, m.
  [[nodiscard]] double Distance(const Eigen::Vector3d& p) const {
    // Search shells of cells around p's cell until the shell is farther than the best so far.
    const Eigen::Vector3i c = Cell(p);
    const double outside = (lo_ - p).cwiseMax(p - hi_).cwiseMax(0.0).norm();
    double best = kInf;
    const int max_shell = std::max({dims_[0], dims_[1], dims_[2]});
    const double min_size = std::min({size_[0], size_[1], size_[2]});
    for (int shell = 0; shell <= max_shell; ++shell) {
      if (best < outside + (shell - 1) * min_size) break;
      // Only the cells on the surface of the shell's cube: whole rows where k or j is on it,
      // the two end cells of the row otherwise.
      for (int k = std::max(0, c.z() - shell); k <= std::min(dims_[2] - 1, c.z() + shell); ++k) {
        for (int j = std::max(0, c.y() - shell); j <= std::min(dims_[1] - 1, c.y() + shell); ++j) {
          const bool face = std::abs(k - c.z()) == shell || std::abs(j - c.y()) == shell;
          const int step = face ? 1 : std::max(1, 2 * shell);
          for (int i = c.x() - shell; i <= c.x() + shell; i += step) {
            if (i < 0 || i >= dims_[0]) continue;
            for (const int t : buckets_[Index(i, j, k)]) {
              best = std::min(best, PointTriangleDistance(p, t));
            }
          }
        }
      }
    }
    return best;
  }

  // True when p is inside the closed mesh: the majority of three axis-parallel rays cross it an
  // odd number of times (a mesh with small holes still classifies most points right).
  [[nodiscard]] bool Inside(const Eigen::Vector3d& p) const {
    if ((p.array() < lo_.array()).any() || (p.array() > hi_.array()).any()) return false;
    int votes = 0;
    for (int axis = 0; axis < 3; ++axis) votes += RayParity(p, axis) ? 1 : 0;
    return votes >= 2;
  }

  [[nodiscard]] Eigen::Vector3d Vertex(Eigen::Index t, int k) const {
    return mesh_.vertices.col(mesh_.triangles(k, t));
  }

 private:
  [[nodiscard]] Eigen::Vector3i Cell(const Eigen::Vector3d& p) const {
    Eigen::Vector3i c;
    for (int a = 0; a < 3; ++a) {
      c[a] = std::clamp(static_cast<int>(std::floor((p[a] - lo_[a]) / size_[a])), 0, dims_[a] - 1);
    }
    return c;
  }
  [[nodiscard]] size_t Index(int i, int j, int k) const {
    return static_cast<size_t>(i) +
           static_cast<size_t>(dims_[0]) *
               (static_cast<size_t>(j) + static_cast<size_t>(dims_[1]) * k);
  }

  [[nodiscard]] double PointTriangleDistance(const Eigen::Vector3d& p, int t) const {
    // Ericson, Real-Time Collision Detection 5.1.5: the closest point by Voronoi regions.
    const Eigen::Vector3d a = Vertex(t, 0);
    const Eigen::Vector3d b = Vertex(t, 1);
    const Eigen::Vector3d c = Vertex(t, 2);
    const Eigen::Vector3d ab = b - a;
    const Eigen::Vector3d ac = c - a;
    const Eigen::Vector3d ap = p - a;
    const double d1 = ab.dot(ap);
    const double d2 = ac.dot(ap);
    if (d1 <= 0.0 && d2 <= 0.0) return ap.norm();
    const Eigen::Vector3d bp = p - b;
    const double d3 = ab.dot(bp);
    const double d4 = ac.dot(bp);
    if (d3 >= 0.0 && d4 <= d3) return bp.norm();
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) return (p - (a + ab * (d1 / (d1 - d3)))).norm();
    const Eigen::Vector3d cp = p - c;
    const double d5 = ab.dot(cp);
    const double d6 = ac.dot(cp);
    if (d6 >= 0.0 && d5 <= d6) return cp.norm();
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) return (p - (a + ac * (d2 / (d2 - d6)))).norm();
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
      return (p - (b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))))).norm();
    }
    const double denom = 1.0 / (va + vb + vc);
    return (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm();
  }

  // Parity of the crossings of the ray from p along +axis with the triangles (the ray nudged off
  // vertices and edges by a tiny fixed offset, so that no crossing counts twice).
  [[nodiscard]] bool RayParity(const Eigen::Vector3d& p, int axis) const {
    const int u = (axis + 1) % 3;
    const int v = (axis + 2) % 3;
    const double pu = p[u] + 1.234567e-7;
    const double pv = p[v] + 7.654321e-8;
    const Eigen::Vector3i c = Cell(p);
    int crossings = 0;
    // Walk the column of cells along the axis; a triangle in several cells of the column is
    // counted once by the cell holding its crossing point.
    for (int s = c[axis]; s < dims_[axis]; ++s) {
      Eigen::Vector3i cell = c;
      cell[axis] = s;
      for (const int t : buckets_[Index(cell.x(), cell.y(), cell.z())]) {
        const Eigen::Vector3d a = Vertex(t, 0);
        const Eigen::Vector3d b = Vertex(t, 1);
        const Eigen::Vector3d d = Vertex(t, 2);
        // Barycentric coordinates of (pu, pv) in the triangle projected onto the (u, v) plane.
        const double det = (b[u] - a[u]) * (d[v] - a[v]) - (d[u] - a[u]) * (b[v] - a[v]);
        if (det == 0.0) continue;
        const double l1 = ((pu - a[u]) * (d[v] - a[v]) - (d[u] - a[u]) * (pv - a[v])) / det;
        const double l2 = ((b[u] - a[u]) * (pv - a[v]) - (pu - a[u]) * (b[v] - a[v])) / det;
        if (l1 < 0.0 || l2 < 0.0 || l1 + l2 > 1.0) continue;
        const double hit = a[axis] + l1 * (b[axis] - a[axis]) + l2 * (d[axis] - a[axis]);
        if (hit <= p[axis]) continue;
        Eigen::Vector3d at = p;
        at[axis] = hit;
        if (Cell(at)[axis] != s) continue;
        ++crossings;
      }
    }
    return crossings % 2 == 1;
  }

  const TriangleMesh& mesh_;
  Eigen::Vector3d lo_, hi_;
  int dims_[3] = {1, 1, 1};
  double size_[3] = {1, 1, 1};
  std::vector<std::vector<int>> buckets_;
};

// A surface point and its outward unit normal, in the shape frame S.
struct SurfaceSample {
  Eigen::Vector3d p;
  Eigen::Vector3d n;
};

// The shape in its own frame S: signed distance, box and surface samples.
class ShapeOracle {
 public:
  explicit ShapeOracle(const LinkShape& shape) : shape_(shape) {
    if (shape.kind == LinkShape::Kind::kMesh) index_ = std::make_unique<MeshIndex>(*shape.mesh);
  }

  [[nodiscard]] double SignedDistance(const Eigen::Vector3d& p) const {
    switch (shape_.kind) {
      case LinkShape::Kind::kSphere:
        return p.norm() - shape_.radius;
      case LinkShape::Kind::kBox: {
        const Eigen::Vector3d q = p.cwiseAbs() - 0.5 * shape_.size;
        return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
      }
      case LinkShape::Kind::kCylinder: {
        const double dr = std::hypot(p.x(), p.y()) - shape_.radius;
        const double dz = std::abs(p.z()) - 0.5 * shape_.length;
        return std::hypot(std::max(dr, 0.0), std::max(dz, 0.0)) + std::min(std::max(dr, dz), 0.0);
      }
      case LinkShape::Kind::kCapsule: {
        const double z = std::clamp(p.z(), -0.5 * shape_.length, 0.5 * shape_.length);
        return (p - Eigen::Vector3d(0.0, 0.0, z)).norm() - shape_.radius;
      }
      case LinkShape::Kind::kMesh: {
        const double d = index_->Distance(p);
        return index_->Inside(p) ? -d : d;
      }
    }
    return kInf;
  }

  [[nodiscard]] Eigen::AlignedBox3d Box() const {
    const double r = shape_.radius;
    switch (shape_.kind) {
      case LinkShape::Kind::kSphere:
        return {Eigen::Vector3d::Constant(-r), Eigen::Vector3d::Constant(r)};
      case LinkShape::Kind::kBox:
        return {-0.5 * shape_.size, 0.5 * shape_.size};
      case LinkShape::Kind::kCylinder:
        return {Eigen::Vector3d(-r, -r, -0.5 * shape_.length),
                Eigen::Vector3d(r, r, 0.5 * shape_.length)};
      case LinkShape::Kind::kCapsule:
        return {Eigen::Vector3d(-r, -r, -0.5 * shape_.length - r),
                Eigen::Vector3d(r, r, 0.5 * shape_.length + r)};
      case LinkShape::Kind::kMesh:
        return {shape_.mesh->vertices.rowwise().minCoeff(),
                shape_.mesh->vertices.rowwise().maxCoeff()};
    }
    return {};
  }

  // Surface samples so that every surface point lies within `spacing` of one.
  [[nodiscard]] std::vector<SurfaceSample> Sample(double spacing) const {
    std::vector<SurfaceSample> out;
    const auto steps = [spacing](double length) {
      return std::max(1, static_cast<int>(std::ceil(length / spacing)));
    };
    const double r = shape_.radius;
    switch (shape_.kind) {
      case LinkShape::Kind::kSphere:
      case LinkShape::Kind::kCapsule: {
        // Latitude rings on the two hemispheres (joined by the side for a capsule).
        const double half = shape_.kind == LinkShape::Kind::kCapsule ? 0.5 * shape_.length : 0.0;
        const int lat = steps(0.5 * kPi * r);
        for (int side = -1; side <= 1; side += 2) {
          for (int i = 0; i <= lat; ++i) {
            const double phi = 0.5 * kPi * i / lat;  // from the pole
            const double ring = r * std::sin(phi);
            const int around = std::max(1, steps(2.0 * kPi * ring));
            for (int k = 0; k < around; ++k) {
              const double theta = 2.0 * kPi * k / around;
              const Eigen::Vector3d n(std::sin(phi) * std::cos(theta),
                                      std::sin(phi) * std::sin(theta), side * std::cos(phi));
              out.push_back({Eigen::Vector3d(0.0, 0.0, side * half) + r * n, n});
            }
          }
        }
        if (half > 0.0) AddCylinderSide(r, shape_.length, spacing, &out);
        break;
      }
      case LinkShape::Kind::kCylinder: {
        AddCylinderSide(r, shape_.length, spacing, &out);
        const int rings = steps(r);
        for (int side = -1; side <= 1; side += 2) {
          for (int i = 0; i <= rings; ++i) {
            const double ring = r * i / rings;
            const int around = std::max(1, steps(2.0 * kPi * ring));
            for (int k = 0; k < around; ++k) {
              const double theta = 2.0 * kPi * k / around;
              out.push_back({Eigen::Vector3d(ring * std::cos(theta), ring * std::sin(theta),
                                             side * 0.5 * shape_.length),
                             Eigen::Vector3d(0.0, 0.0, side)});
            }
          }
        }
        break;
      }
      case LinkShape::Kind::kBox: {
        const Eigen::Vector3d h = 0.5 * shape_.size;
        for (int axis = 0; axis < 3; ++axis) {
          const int u = (axis + 1) % 3;
          const int v = (axis + 2) % 3;
          const int nu = steps(shape_.size[u]);
          const int nv = steps(shape_.size[v]);
          for (int side = -1; side <= 1; side += 2) {
            for (int i = 0; i <= nu; ++i) {
              for (int j = 0; j <= nv; ++j) {
                Eigen::Vector3d p;
                p[axis] = side * h[axis];
                p[u] = -h[u] + shape_.size[u] * i / nu;
                p[v] = -h[v] + shape_.size[v] * j / nv;
                Eigen::Vector3d n = Eigen::Vector3d::Zero();
                n[axis] = side;
                out.push_back({p, n});
              }
            }
          }
        }
        break;
      }
      case LinkShape::Kind::kMesh: {
        // Every vertex once (with the normal of a triangle using it), and inner points of the
        // triangles larger than the spacing: every surface point is then within `spacing` of a
        // sample.
        const TriangleMesh& m = *shape_.mesh;
        std::vector<char> seen(static_cast<size_t>(m.vertices.cols()), 0);
        for (Eigen::Index t = 0; t < m.triangles.cols(); ++t) {
          const Eigen::Vector3d a = index_->Vertex(t, 0);
          const Eigen::Vector3d b = index_->Vertex(t, 1);
          const Eigen::Vector3d c = index_->Vertex(t, 2);
          Eigen::Vector3d n = (b - a).cross(c - a);
          if (!(n.norm() > 0.0)) continue;
          n.normalize();
          for (int k = 0; k < 3; ++k) {
            const int v = m.triangles(k, t);
            if (seen[static_cast<size_t>(v)]) continue;
            seen[static_cast<size_t>(v)] = 1;
            out.push_back({m.vertices.col(v), n});
          }
          const int k = steps(std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()}));
          if (k == 1) continue;
          for (int i = 0; i <= k; ++i) {
            for (int j = 0; i + j <= k; ++j) {
              if ((i == 0 && j == 0) || (i == k) || (j == k)) continue;  // the vertices
              out.push_back({a + (b - a) * (static_cast<double>(i) / k) +
                                 (c - a) * (static_cast<double>(j) / k),
                             n});
            }
          }
        }
        break;
      }
    }
    return out;
  }

 private:
  static void AddCylinderSide(double r, double length, double spacing,
                              std::vector<SurfaceSample>* out) {
    const int along = std::max(1, static_cast<int>(std::ceil(length / spacing)));
    const int around = std::max(3, static_cast<int>(std::ceil(2.0 * kPi * r / spacing)));
    for (int i = 0; i <= along; ++i) {
      const double z = -0.5 * length + length * i / along;
      for (int k = 0; k < around; ++k) {
        const double theta = 2.0 * kPi * k / around;
        const Eigen::Vector3d n(std::cos(theta), std::sin(theta), 0.0);
        out->push_back({Eigen::Vector3d(r * n.x(), r * n.y(), z), n});
      }
    }
  }

  const LinkShape& shape_;
  std::unique_ptr<MeshIndex> index_;
};

// Points bucketed on a grid of cubes, for "every point within r of c" queries.
class PointBuckets {
 public:
  PointBuckets(const std::vector<Eigen::Vector3d>& points, double cell)
      : points_(points), cell_(cell) {
    for (size_t i = 0; i < points.size(); ++i)
      buckets_[Key(Cell(points[i]))].push_back(static_cast<int>(i));
  }

  template <typename F>
  void ForEachWithin(const Eigen::Vector3d& c, double r, F&& f) const {
    const Eigen::Vector3i lo = Cell(c - Eigen::Vector3d::Constant(r));
    const Eigen::Vector3i hi = Cell(c + Eigen::Vector3d::Constant(r));
    const double r2 = r * r;
    for (int k = lo.z(); k <= hi.z(); ++k) {
      for (int j = lo.y(); j <= hi.y(); ++j) {
        for (int i = lo.x(); i <= hi.x(); ++i) {
          const auto it = buckets_.find(Key(Eigen::Vector3i(i, j, k)));
          if (it == buckets_.end()) continue;
          for (const int p : it->second) {
            if ((points_[static_cast<size_t>(p)] - c).squaredNorm() <= r2) f(p);
          }
        }
      }
    }
  }

 private:
  [[nodiscard]] Eigen::Vector3i Cell(const Eigen::Vector3d& p) const {
    return (p / cell_).array().floor().cast<int>();
  }
  static int64_t Key(const Eigen::Vector3i& c) {
    return (static_cast<int64_t>(c.x()) * 73856093) ^ (static_cast<int64_t>(c.y()) * 19349663) ^
           (static_cast<int64_t>(c.z()) * 83492791);
  }

  const std::vector<Eigen::Vector3d>& points_;
  double cell_;
  std::unordered_map<int64_t, std::vector<int>> buckets_;
};

void Validate(const LinkShape& shape, const SphereCoverParams& params) {
  if (!PositiveFinite(params.tolerance) || params.max_spheres_per_shape < 1) {
    std::ostringstream msg;
    msg << "sphere cover: tolerance must be positive and finite and max_spheres_per_shape >= 1, "
           "got "
        << params.tolerance << " and " << params.max_spheres_per_shape;
    Fail(shape, msg.str());
  }
  if (!shape.X_LS.matrix().allFinite()) Fail(shape, "pose is not finite");
  std::ostringstream msg;
  switch (shape.kind) {
    case LinkShape::Kind::kSphere:
      if (!PositiveFinite(shape.radius)) msg << "sphere radius " << shape.radius;
      break;
    case LinkShape::Kind::kBox:
      if (!(shape.size.array() > 0.0).all() || !shape.size.allFinite()) {
        msg << "box size [" << shape.size.transpose() << "]";
      }
      break;
    case LinkShape::Kind::kCylinder:
    case LinkShape::Kind::kCapsule:
      if (!PositiveFinite(shape.radius) || !PositiveFinite(shape.length)) {
        msg << ToString(shape.kind) << " radius " << shape.radius << " and length " << shape.length;
      }
      break;
    case LinkShape::Kind::kMesh:
      if (!shape.mesh || shape.mesh->triangles.cols() == 0 || shape.mesh->vertices.cols() < 3) {
        Fail(shape, "mesh has no triangles");
      }
      if (!shape.mesh->vertices.allFinite()) Fail(shape, "mesh has non-finite vertices");
      if ((shape.mesh->triangles.array() < 0).any() ||
          (shape.mesh->triangles.array() >= shape.mesh->vertices.cols()).any()) {
        Fail(shape, "mesh has a triangle with a vertex index out of range");
      }
      break;
  }
  if (!msg.str().empty()) Fail(shape, msg.str() + " must be positive and finite");
}

}  // namespace

const char* ToString(LinkShape::Kind kind) {
  switch (kind) {
    case LinkShape::Kind::kSphere:
      return "sphere";
    case LinkShape::Kind::kBox:
      return "box";
    case LinkShape::Kind::kCylinder:
      return "cylinder";
    case LinkShape::Kind::kCapsule:
      return "capsule";
    case LinkShape::Kind::kMesh:
      return "mesh";
  }
  return "unknown";
}

double ShapeSignedDistance(const LinkShape& shape, const Eigen::Vector3d& p_L) {
  const ShapeOracle oracle(shape);
  return oracle.SignedDistance(shape.X_LS.inverse() * p_L);
}

ShapeCover CoverShape(const LinkShape& shape, const SphereCoverParams& params) {
  Validate(shape, params);
  ShapeCover cover;
  if (shape.kind == LinkShape::Kind::kSphere) {
    cover.spheres.push_back({shape.X_LS.translation(), shape.radius});
    return cover;
  }
  const ShapeOracle oracle(shape);
  const double eps = params.tolerance;
  const Eigen::AlignedBox3d box = oracle.Box();
  const Eigen::Vector3d extent = box.sizes();

  // Surface samples every `spacing` (so every surface point is within `spacing` of one); a sphere
  // counts as covering a sample only with that much to spare, which covers the whole surface.
  double spacing = 0.2 * eps;
  {
    const double area =
        2.0 * (extent.x() * extent.y() + extent.y() * extent.z() + extent.z() * extent.x());
    const double estimate = area / (spacing * spacing);
    if (estimate > kMaxSurfaceSamples) spacing *= std::sqrt(estimate / kMaxSurfaceSamples);
  }
  if (shape.kind == LinkShape::Kind::kMesh) {
    const Eigen::Index triangles = shape.mesh->triangles.cols();
    if (static_cast<double>(triangles) > kMaxSurfaceSamples) {
      spacing = std::max(spacing, extent.maxCoeff());  // one sample per triangle corner at least
    }
  }
  if (!(spacing < eps)) {
    std::ostringstream msg;
    msg << "sphere cover: the shape (" << extent.transpose()
        << " m) is too large for the tolerance " << eps << " m";
    Fail(shape, msg.str());
  }
  std::vector<SurfaceSample> surface = oracle.Sample(spacing);
  // Neighbouring samples are at most `spacing` apart along the surface in two directions (grids,
  // rings, subdivided triangles), so no surface point is farther than spacing / sqrt(2) from one.
  double surface_slack = 0.7072 * spacing;
  if (shape.kind == LinkShape::Kind::kMesh) {
    // A fine mesh has far more vertices than the spacing needs: keep one sample per cube of half
    // the spacing. A surface point is then within the covering radius of its triangle (< 0.58
    // spacing, edges being at most the spacing after subdivision) plus a cube's diagonal (0.87
    // spacing) of a kept sample.
    std::set<std::array<int64_t, 3>> taken;
    std::vector<SurfaceSample> kept;
    const double cell = 0.5 * spacing;
    for (const SurfaceSample& s : surface) {
      const Eigen::Vector3d c = ((s.p - box.min()) / cell).array().floor();
      const std::array<int64_t, 3> key = {static_cast<int64_t>(c.x()), static_cast<int64_t>(c.y()),
                                          static_cast<int64_t>(c.z())};
      if (taken.insert(key).second) kept.push_back(s);
    }
    surface = std::move(kept);
    surface_slack = (0.5774 + 0.8661) * spacing;
  }

  // Candidate centres: a grid inside the shape, and every surface sample moved inward by half
  // the tolerance (which always covers that sample, so the greedy choice below cannot get stuck).
  struct Candidate {
    Eigen::Vector3d c;
    double depth;
  };
  std::vector<Candidate> candidates;
  {
    double g = 0.75 * eps;
    const double cells = (extent / g).array().ceil().prod();
    if (cells > kMaxGridCandidates) g *= std::cbrt(cells / kMaxGridCandidates);
    int n[3];
    for (int a = 0; a < 3; ++a) n[a] = std::max(1, static_cast<int>(std::ceil(extent[a] / g)));
    for (int k = 0; k < n[2]; ++k) {
      for (int j = 0; j < n[1]; ++j) {
        for (int i = 0; i < n[0]; ++i) {
          const Eigen::Vector3d c =
              box.min() + extent.cwiseProduct(Eigen::Vector3d((i + 0.5) / n[0], (j + 0.5) / n[1],
                                                              (k + 0.5) / n[2]));
          const double depth = -oracle.SignedDistance(c);
          if (depth > 0.0) candidates.push_back({c, depth});
        }
      }
    }
  }
  const size_t grid_candidates = candidates.size();
  // The medial axis of a cylinder or capsule, where its deepest spheres sit.
  if (shape.kind == LinkShape::Kind::kCylinder || shape.kind == LinkShape::Kind::kCapsule) {
    const int n = std::max(2, static_cast<int>(std::ceil(shape.length / spacing)) + 1);
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d c(0.0, 0.0, -0.5 * shape.length + shape.length * i / (n - 1));
      const double depth = -oracle.SignedDistance(c);
      if (depth > 0.0) candidates.push_back({c, depth});
    }
  }
  // A surface sample moved inward by half the tolerance: always covers that sample (so the
  // greedy choice below cannot get stuck). Inward is against the outward normal; a mesh with
  // flipped triangles is tried both ways, and a shape thinner than the step is stepped into by
  // less.
  const auto inward = [&](const SurfaceSample& s) -> std::optional<Candidate> {
    for (double step = 0.5 * eps; step > 0.01 * eps; step *= 0.25) {
      for (const double sign : {-1.0, 1.0}) {
        const Eigen::Vector3d c = s.p + sign * step * s.n;
        const double depth = -oracle.SignedDistance(c);
        if (depth >= 0.0) return Candidate{c, depth};
        if (shape.kind != LinkShape::Kind::kMesh) break;
      }
    }
    return std::nullopt;
  };
  // One in a few samples as candidates; the ones the cover then misses get their own below.
  constexpr size_t kCandidateStride = 4;
  for (size_t i = 0; i < surface.size(); i += kCandidateStride) {
    if (const auto c = inward(surface[i])) candidates.push_back(*c);
  }

  // What must be covered: the surface (with the sampling slack) and the interior grid points.
  std::vector<Eigen::Vector3d> points;
  std::vector<double> slack;
  points.reserve(surface.size() + grid_candidates);
  for (const SurfaceSample& s : surface) {
    points.push_back(s.p);
    slack.push_back(surface_slack);
  }
  for (size_t i = 0; i < grid_candidates; ++i) {
    points.push_back(candidates[i].c);
    slack.push_back(0.0);
  }
  const PointBuckets buckets(points, std::max(eps, 0.1 * extent.maxCoeff()));
  std::vector<char> covered(points.size(), 0);
  size_t remaining = points.size();
  // Radius of candidate i: its depth plus the tolerance; a point p counts as covered when
  // |p - c| <= radius - slack(p).
  const auto radius = [&](size_t i) { return candidates[i].depth + eps; };
  const auto gain = [&](size_t i) {
    int count = 0;
    const double r = radius(i);
    buckets.ForEachWithin(candidates[i].c, r, [&](int p) {
      if (covered[static_cast<size_t>(p)]) return;
      if ((points[static_cast<size_t>(p)] - candidates[i].c).norm() <=
          r - slack[static_cast<size_t>(p)]) {
        ++count;
      }
    });
    return count;
  };

  // Lazy greedy set cover: the candidate covering the most uncovered points first. Gains only
  // shrink as points get covered, so a popped candidate whose recomputed gain still tops the queue
  // is the true best. Ties go to the lower index (determinism).
  const auto greedy = [&](size_t first_candidate) {
    using Entry = std::pair<int, int>;  // (gain, -index)
    std::priority_queue<Entry> queue;
    for (size_t i = first_candidate; i < candidates.size(); ++i) {
      const int g = gain(i);
      if (g > 0) queue.push({g, -static_cast<int>(i)});
    }
    while (remaining > 0 && !queue.empty()) {
      const auto [stale, neg_index] = queue.top();
      queue.pop();
      const size_t i = static_cast<size_t>(-neg_index);
      const int g = gain(i);
      if (g == 0) continue;
      if (!queue.empty() && g < queue.top().first) {
        queue.push({g, neg_index});
        continue;
      }
      const double r = radius(i);
      buckets.ForEachWithin(candidates[i].c, r, [&](int p) {
        const size_t k = static_cast<size_t>(p);
        if (covered[k]) return;
        if ((points[k] - candidates[i].c).norm() <= r - slack[k]) {
          covered[k] = 1;
          --remaining;
        }
      });
      cover.spheres.push_back({shape.X_LS * candidates[i].c, r});
      if (static_cast<int>(cover.spheres.size()) > params.max_spheres_per_shape) {
        std::ostringstream msg;
        msg << "sphere cover: a " << ToString(shape.kind) << " of " << extent.transpose()
            << " m needs more than " << params.max_spheres_per_shape << " spheres at tolerance "
            << eps << " m (raise the robot description's sphere_tolerance, or list this link's "
            << "spheres there)";
        Fail(shape, msg.str());
      }
    }
  };
  greedy(0);
  if (remaining > 0) {
    // The samples no candidate reached: each gets its own, then the greedy choice goes on.
    const size_t first = candidates.size();
    for (size_t k = 0; k < surface.size(); ++k) {
      if (covered[k]) continue;
      if (const auto c = inward(surface[k])) candidates.push_back(*c);
    }
    greedy(first);
  }
  if (remaining > 0) {
    std::ostringstream msg;
    msg << "sphere cover: " << remaining << " surface points could not be covered";
    Fail(shape, msg.str());
  }

  // Measure the excess on points of every sphere's surface (Fibonacci lattice).
  const Eigen::Isometry3d X_SL = shape.X_LS.inverse();
  constexpr int kProbe = 256;
  const double golden = kPi * (3.0 - std::sqrt(5.0));
  for (const CoverSphere& s : cover.spheres) {
    for (int k = 0; k < kProbe; ++k) {
      const double z = 1.0 - 2.0 * (k + 0.5) / kProbe;
      const double ring = std::sqrt(1.0 - z * z);
      const Eigen::Vector3d dir(ring * std::cos(golden * k), ring * std::sin(golden * k), z);
      cover.excess =
          std::max(cover.excess, oracle.SignedDistance(X_SL * (s.p_LC + s.radius * dir)));
    }
  }
  return cover;
}

}  // namespace foresight::planning
