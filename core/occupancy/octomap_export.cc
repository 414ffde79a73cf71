#include "core/occupancy/octomap_export.h"

#include <octomap/OcTree.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace foresight::occupancy {

namespace {

float LogOdds(double p) { return static_cast<float>(std::log(p / (1.0 - p))); }

void ValidateParams(const OctomapExportParams& params) {
  const bool ordered =
      0.0 < params.clamping_min && params.clamping_min < params.occupancy_threshold &&
      params.occupancy_threshold < params.clamping_max && params.clamping_max < 1.0;
  if (!ordered) {  // also false for NaN
    throw std::invalid_argument(
        "OctomapExportParams: need 0 < clamping_min < occupancy_threshold < clamping_max < 1, "
        "got " +
        std::to_string(params.clamping_min) + ", " + std::to_string(params.occupancy_threshold) +
        ", " + std::to_string(params.clamping_max));
  }
}

void ValidateVoxels(const GridSpec& grid, const std::vector<VoxelProbability>& voxels) {
  std::vector<int64_t> indices;
  indices.reserve(voxels.size());
  for (size_t k = 0; k < voxels.size(); ++k) {
    const VoxelProbability& v = voxels[k];
    if (v.index < 0 || v.index >= grid.size()) {
      throw std::invalid_argument("SerializeOctomap: voxel " + std::to_string(k) + " has index " +
                                  std::to_string(v.index) + " outside the grid [0, " +
                                  std::to_string(grid.size()) + ")");
    }
    if (!(v.probability >= 0.f && v.probability <= 1.f)) {
      throw std::invalid_argument("SerializeOctomap: voxel " + std::to_string(k) + " (index " +
                                  std::to_string(v.index) + ") has probability " +
                                  std::to_string(v.probability) + ", not in [0, 1]");
    }
    indices.push_back(v.index);
  }
  std::sort(indices.begin(), indices.end());
  const auto repeat = std::adjacent_find(indices.begin(), indices.end());
  if (repeat != indices.end()) {
    throw std::invalid_argument("SerializeOctomap: voxel index " + std::to_string(*repeat) +
                                " is listed more than once");
  }
}

OctomapFormat FormatOf(const std::string& path) {
  const auto ends_with = [&](const char* suffix) {
    const std::string s(suffix);
    return path.size() >= s.size() && path.compare(path.size() - s.size(), s.size(), s) == 0;
  };
  if (ends_with(".bt")) return OctomapFormat::kBinary;
  if (ends_with(".ot")) return OctomapFormat::kFull;
  throw std::invalid_argument("WriteOctomapFile: '" + path +
                              "' must end in .bt (binary occupancy) or .ot (full probabilities)");
}

std::vector<VoxelProbability> AllAt(const SweptVolume& volume, float probability) {
  std::vector<VoxelProbability> voxels;
  voxels.reserve(volume.indices().size());
  for (const int64_t index : volume.indices()) voxels.push_back({index, probability});
  return voxels;
}

}  // namespace

std::string SerializeOctomap(const GridSpec& grid, const std::vector<VoxelProbability>& voxels,
                             OctomapFormat format, const OctomapExportParams& params) {
  grid.Validate();
  ValidateParams(params);
  ValidateVoxels(grid, voxels);

  octomap::OcTree tree(grid.voxel_size);
  tree.setClampingThresMin(params.clamping_min);
  tree.setClampingThresMax(params.clamping_max);
  tree.setOccupancyThres(params.occupancy_threshold);
  for (const VoxelProbability& v : voxels) {
    const Eigen::Vector3d centre = grid.Center(v.index);
    octomap::OcTreeKey key;
    if (!tree.coordToKeyChecked(centre.x(), centre.y(), centre.z(), key)) {
      throw std::invalid_argument("SerializeOctomap: voxel " + std::to_string(v.index) +
                                  " lies outside the range an OcTree of resolution " +
                                  std::to_string(grid.voxel_size) + " m can hold");
    }
    // setNodeValue clamps to the range set above; lazy: inner nodes once, below.
    tree.setNodeValue(key, LogOdds(v.probability), /*lazy_eval=*/true);
  }
  tree.updateInnerOccupancy();

  std::ostringstream out(std::ios::out | std::ios::binary);
  // writeBinary turns the tree into maximum-likelihood occupancy and prunes it; the tree is ours.
  const bool ok = format == OctomapFormat::kBinary ? tree.writeBinary(out) : tree.write(out);
  if (!ok || !out) throw std::runtime_error("SerializeOctomap: OctoMap failed to serialize");
  return out.str();
}

std::string SerializeOctomap(const SweptVolume& volume, OctomapFormat format, float probability,
                             const OctomapExportParams& params) {
  return SerializeOctomap(volume.grid(), AllAt(volume, probability), format, params);
}

void WriteOctomapFile(const std::string& path, const GridSpec& grid,
                      const std::vector<VoxelProbability>& voxels,
                      const OctomapExportParams& params) {
  const std::string bytes = SerializeOctomap(grid, voxels, FormatOf(path), params);
  std::ofstream file(path, std::ios::out | std::ios::binary | std::ios::trunc);
  if (!file) throw std::runtime_error("WriteOctomapFile: cannot open '" + path + "' for writing");
  file.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  file.close();
  if (!file) throw std::runtime_error("WriteOctomapFile: writing '" + path + "' failed");
}

void WriteOctomapFile(const std::string& path, const SweptVolume& volume, float probability,
                      const OctomapExportParams& params) {
  WriteOctomapFile(path, volume.grid(), AllAt(volume, probability), params);
}

}  // namespace foresight::occupancy
