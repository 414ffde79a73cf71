#include "core/occupancy/grid_spec.h"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace foresight::occupancy {

namespace {

std::string Describe(const GridSpec& grid) {
  std::ostringstream out;
  out << "origin (" << grid.origin.x() << ", " << grid.origin.y() << ", " << grid.origin.z()
      << ") m, dims " << grid.dims.x() << " x " << grid.dims.y() << " x " << grid.dims.z()
      << ", voxel_size " << grid.voxel_size << " m";
  return out.str();
}

}  // namespace

void GridSpec::Validate() const {
  if (!(std::isfinite(voxel_size) && voxel_size > 0.0)) {
    throw std::invalid_argument("GridSpec: voxel_size must be finite and > 0 (" + Describe(*this) +
                                ")");
  }
  if (!origin.allFinite()) {
    throw std::invalid_argument("GridSpec: origin must be finite (" + Describe(*this) + ")");
  }
  if (dims.minCoeff() <= 0) {
    throw std::invalid_argument("GridSpec: every dimension must be > 0 (" + Describe(*this) + ")");
  }
  // In double: the product of three ints can overflow int64.
  const double voxels = static_cast<double>(dims.x()) * dims.y() * dims.z();
  constexpr double kMaxVoxels = 2147483648.0;  // 2^31
  if (voxels > kMaxVoxels) {
    throw std::invalid_argument("GridSpec: more than 2^31 voxels (" + Describe(*this) + ")");
  }
  if (!max_corner().allFinite()) {
    throw std::invalid_argument("GridSpec: the grid's far corner is not finite (" +
                                Describe(*this) + ")");
  }
}

}  // namespace foresight::occupancy
