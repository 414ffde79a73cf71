#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace foresight::planning {

// OctoMap's two file formats.
enum class OctreeFormat {
  kBinary,  // .bt: OcTree::writeBinary, two bits of occupancy per child
  kFull,    // .ot: AbstractOcTree::write, every node's float log-odds
};

// Bounds on the OctoMap files a scene may use: OctoMap's readers trust their input (they recurse
// as deep as the data says and read past a truncated end), so a file is checked against these
// before OctoMap sees it.
struct OctreeFileLimits {
  int64_t max_bytes = int64_t{32} << 20;  // file size, bytes (32 MiB)
  int64_t max_nodes = int64_t{1} << 21;   // tree nodes, inner ones included (about 200 MB parsed)
  double min_resolution = 0.001;          // leaf edge, m: finer has no use in a robot cell
  double max_resolution = 10.0;           // leaf edge, m
};

// What the check of one file found.
struct OctreeFileInfo {
  OctreeFormat format = OctreeFormat::kBinary;
  double resolution = 0.0;      // leaf edge length, m
  int64_t nodes = 0;            // every node of the tree (the header's "size")
  int64_t occupied_leaves = 0;  // leaves OctoMap will read as occupied
  int depth = 0;                // deepest node, root = 0, at most 16
  size_t data_offset = 0;       // where the node data starts in the file
};

// Checks the bytes of an OctoMap file of `format` before it is parsed: the format's first line,
// a header naming an "OcTree" (no other tree type: their nodes have other payloads) with a
// resolution within the limits and a node count in 1..max_nodes, and node data that is complete
// (exactly `size` nodes, no byte missing or left over), at most 16 levels deep (OctoMap's key
// depth), with finite log-odds (.ot). Throws std::invalid_argument starting with `name` (the
// file as the scene names it) and saying what is wrong.
[[nodiscard]] OctreeFileInfo CheckOctreeFile(std::string_view bytes, OctreeFormat format,
                                             const std::string& name,
                                             const OctreeFileLimits& limits = {});

}  // namespace foresight::planning
