#include "core/planning/octree_file.h"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <stdexcept>

namespace foresight::planning {
namespace {

// OctoMap's key depth: a node at this depth is a leaf of the finest resolution.
constexpr int kMaxDepth = 16;

constexpr std::string_view kFullFirstLine = "# Octomap OcTree file";
constexpr std::string_view kBinaryFirstLine = "# Octomap OcTree binary file";

// Walks the node data of one file the way OctoMap's readers do, without building anything.
class NodeWalker {
 public:
  NodeWalker(std::string_view data, const std::string& name, int64_t max_nodes)
      : data_(data), name_(name), max_nodes_(max_nodes) {}

  // OccupancyOcTreeBase::readBinaryNode: two bytes give each child's kind in two bits (01
  // occupied leaf, 10 free leaf, 11 inner node, 00 absent); inner children follow in order.
  void BinaryNode(int depth) {
    Visit(depth);
    const unsigned char low = Byte();
    const unsigned char high = Byte();
    int kinds[8];
    bool any_child = false;
    for (int i = 0; i < 8; ++i) {
      const unsigned char byte = i < 4 ? low : high;
      const int bits = (byte >> (2 * (i % 4))) & 3;
      kinds[i] = bits;
      if (bits == 0) continue;
      any_child = true;
      if (bits == 3) {
        if (depth + 1 >= kMaxDepth) Fail("a node deeper than OctoMap's 16 levels");
        continue;  // counted when visited
      }
      Visit(depth + 1);
      if (bits == 2) ++occupied_leaves_;  // bit 1 set, bit 0 clear: an occupied leaf
    }
    if (!any_child) Fail("an inner node without children (the data is damaged)");
    for (int i = 0; i < 8; ++i) {
      if (kinds[i] == 3) BinaryNode(depth + 1);
    }
  }

  // OcTreeBaseImpl::readNodesRecurs for OcTreeNode: the node's float log-odds, then one byte
  // with a bit per existing child; children follow in order.
  void FullNode(int depth) {
    Visit(depth);
    float log_odds = 0.0f;
    const std::string_view bytes = Take(sizeof(float));
    std::memcpy(&log_odds, bytes.data(), sizeof(float));
    if (!std::isfinite(log_odds)) Fail("a node whose log-odds are not finite");
    const unsigned char children = Byte();
    if (children == 0) {
      // OcTree's default occupancy threshold is p = 0.5, i.e. log-odds 0.
      if (log_odds >= 0.0f) ++occupied_leaves_;
      return;
    }
    if (depth + 1 > kMaxDepth) Fail("a node deeper than OctoMap's 16 levels");
    for (int i = 0; i < 8; ++i) {
      if ((children >> i) & 1) FullNode(depth + 1);
    }
  }

  [[nodiscard]] int64_t nodes() const { return nodes_; }
  [[nodiscard]] int64_t occupied_leaves() const { return occupied_leaves_; }
  [[nodiscard]] int depth() const { return depth_; }
  [[nodiscard]] size_t remaining() const { return data_.size() - pos_; }

 private:
  [[noreturn]] void Fail(const std::string& what) const {
    std::ostringstream msg;
    msg << name_ << ": " << what << " at byte " << pos_ << " of the node data";
    throw std::invalid_argument(msg.str());
  }
  void Visit(int depth) {
    if (++nodes_ > max_nodes_) {
      throw std::invalid_argument(name_ + ": holds more nodes than the limit of " +
                                  std::to_string(max_nodes_));
    }
    if (depth > depth_) depth_ = depth;
  }
  std::string_view Take(size_t n) {
    if (data_.size() - pos_ < n) Fail("the file ends inside a node (truncated)");
    const std::string_view out = data_.substr(pos_, n);
    pos_ += n;
    return out;
  }
  unsigned char Byte() { return static_cast<unsigned char>(Take(1)[0]); }

  std::string_view data_;
  const std::string& name_;
  const int64_t max_nodes_;
  size_t pos_ = 0;
  int64_t nodes_ = 0;
  int64_t occupied_leaves_ = 0;
  int depth_ = 0;
};

// One whitespace-separated token from `pos` on, or "" at the end.
std::string_view NextToken(std::string_view text, size_t* pos) {
  size_t p = *pos;
  while (p < text.size() && std::isspace(static_cast<unsigned char>(text[p]))) ++p;
  const size_t start = p;
  while (p < text.size() && !std::isspace(static_cast<unsigned char>(text[p]))) ++p;
  *pos = p;
  return text.substr(start, p - start);
}

// Moves `pos` past the next line break (or to the end).
void SkipLine(std::string_view text, size_t* pos) {
  const size_t eol = text.find('\n', *pos);
  *pos = eol == std::string_view::npos ? text.size() : eol + 1;
}

}  // namespace

OctreeFileInfo CheckOctreeFile(std::string_view bytes, OctreeFormat format, const std::string& name,
                               const OctreeFileLimits& limits) {
  const auto fail = [&name](const std::string& what) {
    throw std::invalid_argument(name + ": " + what);
  };
  if (bytes.empty()) fail("the file is empty");
  if (static_cast<int64_t>(bytes.size()) > limits.max_bytes) {
    fail("the file has " + std::to_string(bytes.size()) + " bytes, more than the limit of " +
         std::to_string(limits.max_bytes));
  }
  const std::string_view first = format == OctreeFormat::kFull ? kFullFirstLine : kBinaryFirstLine;
  if (bytes.substr(0, first.size()) != first) {
    fail(std::string("not an OctoMap ") + (format == OctreeFormat::kFull ? ".ot" : ".bt") +
         " file (its first line must start with \"" + std::string(first) + "\")");
  }

  // The header, as AbstractOcTree::readHeader reads it: keyword lines up to "data".
  size_t pos = 0;
  SkipLine(bytes, &pos);
  std::string id;
  bool has_size = false, has_res = false, has_data = false;
  uint64_t size = 0;
  double res = 0.0;
  while (!has_data) {
    const std::string_view token = NextToken(bytes, &pos);
    if (token.empty()) break;
    if (token == "data") {
      SkipLine(bytes, &pos);
      has_data = true;
    } else if (token[0] == '#') {
      SkipLine(bytes, &pos);
    } else if (token == "id") {
      id = std::string(NextToken(bytes, &pos));
    } else if (token == "size") {
      const std::string_view v = NextToken(bytes, &pos);
      const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), size);
      if (ec != std::errc() || end != v.data() + v.size()) {
        fail("header size '" + std::string(v.substr(0, 32)) + "' is not a node count");
      }
      has_size = true;
    } else if (token == "res") {
      const std::string v(NextToken(bytes, &pos).substr(0, 64));
      char* end = nullptr;
      res = std::strtod(v.c_str(), &end);
      if (v.empty() || end != v.c_str() + v.size()) {
        fail("header res '" + v + "' is not a number");
      }
      has_res = true;
    } else {
      fail("unknown header keyword '" + std::string(token.substr(0, 32)) + "'");
    }
  }
  if (!has_data) fail("the header has no 'data' line (truncated)");
  if (id == "1") id = "OcTree";  // OctoMap's deprecated id of the same type
  if (id != "OcTree") {
    fail("holds a " + (id.empty() ? std::string("tree of unnamed type") : id.substr(0, 32)) +
         ", not an OcTree");
  }
  if (!has_res || !(res >= limits.min_resolution && res <= limits.max_resolution)) {
    std::ostringstream msg;
    msg << "resolution " << (has_res ? std::to_string(res) : std::string("missing"))
        << " m is outside [" << limits.min_resolution << ", " << limits.max_resolution << "] m";
    fail(msg.str());
  }
  if (!has_size) fail("the header has no node count (size)");
  if (size == 0) fail("holds no nodes (an empty map)");
  if (size > static_cast<uint64_t>(limits.max_nodes)) {
    fail("holds " + std::to_string(size) + " nodes, more than the limit of " +
         std::to_string(limits.max_nodes));
  }

  NodeWalker walker(bytes.substr(pos), name, limits.max_nodes);
  if (format == OctreeFormat::kFull) {
    walker.FullNode(0);
  } else {
    walker.BinaryNode(0);
  }
  if (static_cast<uint64_t>(walker.nodes()) != size) {
    fail("the header announces " + std::to_string(size) + " nodes but the data holds " +
         std::to_string(walker.nodes()) + " (the file is damaged)");
  }
  if (walker.remaining() != 0) {
    fail(std::to_string(walker.remaining()) +
         " bytes follow the last node (the file is damaged or not one tree)");
  }
  OctreeFileInfo info;
  info.format = format;
  info.resolution = res;
  info.nodes = walker.nodes();
  info.occupied_leaves = walker.occupied_leaves();
  info.depth = walker.depth();
  info.data_offset = pos;
  return info;
}

}  // namespace foresight::planning
