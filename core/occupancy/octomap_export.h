#pragma once

#include <string>
#include <vector>

#include "core/occupancy/grid_spec.h"
#include "core/occupancy/swept_volume.h"
#include "core/occupancy/voxel_probability.h"

namespace foresight::occupancy {

// The two OctoMap file formats.
enum class OctomapFormat {
  kBinary,  // .bt: occupied / free per voxel only (at the occupancy threshold), pruned
  kFull,    // .ot: the full probability of every voxel, as an octomap::OcTree
};

// How voxels become an octomap::OcTree.
struct OctomapExportParams {
  // Probability at or above which a voxel counts as occupied (what .bt keeps, and what FCL and
  // viewers treat as an obstacle); in (0, 1).
  double occupancy_threshold = 0.5;
  // The tree's clamping range, probabilities, 0 < clamping_min < occupancy_threshold <
  // clamping_max < 1. OctoMap's defaults [0.1192, 0.971] would distort predicted probabilities;
  // these keep every float probability within 1e-6 of itself.
  double clamping_min = 1e-6;
  double clamping_max = 1.0 - 1e-6;
};

// The serialized octomap::OcTree (exactly the bytes of a .bt or .ot file) holding one leaf per
// voxel at the grid's resolution, at the voxel centre, with the voxel's probability (clamped to
// the params' range). Voxels not listed are unknown. The tree's cells line up with the grid's
// voxels when grid.origin is a multiple of grid.voxel_size (OctoMap cells are aligned to the
// world origin); otherwise each voxel lands in the cell holding its centre. Throws
// std::invalid_argument for an invalid grid or params, an index outside the grid, a repeated
// index, or a probability that is not in [0, 1].
[[nodiscard]] std::string SerializeOctomap(const GridSpec& grid,
                                           const std::vector<VoxelProbability>& voxels,
                                           OctomapFormat format,
                                           const OctomapExportParams& params = {});
// A swept volume as a tree whose member voxels have probability `probability`.
[[nodiscard]] std::string SerializeOctomap(const SweptVolume& volume, OctomapFormat format,
                                           float probability = 1.f,
                                           const OctomapExportParams& params = {});

// Writes the tree of SerializeOctomap to `path`, in the format its extension names (".bt" or
// ".ot"). Throws std::invalid_argument as SerializeOctomap does or for another extension, and
// std::runtime_error when the file cannot be written.
void WriteOctomapFile(const std::string& path, const GridSpec& grid,
                      const std::vector<VoxelProbability>& voxels,
                      const OctomapExportParams& params = {});
void WriteOctomapFile(const std::string& path, const SweptVolume& volume, float probability = 1.f,
                      const OctomapExportParams& params = {});

}  // namespace foresight::occupancy
