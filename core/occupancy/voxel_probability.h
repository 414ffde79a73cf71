#pragma once

#include <cstdint>

namespace foresight::occupancy {

// One voxel of a GridSpec with a probability of being occupied.
struct VoxelProbability {
  int64_t index = 0;        // linear voxel index in the grid (GridSpec::IndexOf)
  float probability = 0.f;  // in [0, 1]

  bool operator==(const VoxelProbability& o) const {
    return index == o.index && probability == o.probability;
  }
  bool operator!=(const VoxelProbability& o) const { return !(*this == o); }
};

}  // namespace foresight::occupancy
