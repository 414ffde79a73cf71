// Fuzz target: OctoMap file loading as a scene's octree obstacle reads it
// (planning::OctreeDistance): the first byte picks .bt (even) or .ot (odd), the rest is the file.
// A tree that loads is then queried (occupancy and FCL distance at a few points). Every input
// must load or be refused with std::invalid_argument.
#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "core/planning/fcl_distance.h"
#include "fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string path = foresight::fuzz::WriteScratchFile(
      (data[0] & 1) == 0 ? "tree.bt" : "tree.ot", data + 1, size - 1);
  try {
    const foresight::planning::OctreeDistance tree(path, Eigen::Isometry3d::Identity());
    for (const Eigen::Vector3d& p :
         {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0.3, -0.2, 0.9), Eigen::Vector3d(5, 5, 5)}) {
      (void)tree.IsOccupied(p);
      (void)tree.Distance(p);
    }
    (void)tree.occupied_bounds_W();
  } catch (const std::invalid_argument&) {
    // Refused: the expected outcome of most inputs.
  }
  return 0;
}
