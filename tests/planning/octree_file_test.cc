#include "core/planning/octree_file.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <octomap/ColorOcTree.h>
#include <octomap/OcTree.h>

#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "core/planning/fcl_distance.h"
#include "tests/testing/temp_dir.h"

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;

// A small tree with occupied and free leaves at two depths.
octomap::OcTree SampleTree(double resolution = 0.05) {
  octomap::OcTree tree(resolution);
  for (int i = 0; i < 6; ++i) {
    tree.updateNode(octomap::point3d(0.05f * i, 0.02f, 0.3f), true);
    tree.updateNode(octomap::point3d(0.05f * i, -0.4f, 0.1f), false);
  }
  tree.updateNode(octomap::point3d(1.0f, 1.0f, 1.0f), true);
  tree.updateInnerOccupancy();
  return tree;
}

std::string Binary(const octomap::OcTree& tree) {
  std::ostringstream s;
  EXPECT_TRUE(tree.writeBinaryConst(s));
  return s.str();
}

std::string Full(const octomap::AbstractOcTree& tree) {
  std::ostringstream s;
  EXPECT_TRUE(tree.write(s));
  return s.str();
}

int64_t OccupiedLeaves(const octomap::OcTree& tree) {
  int64_t n = 0;
  for (auto it = tree.begin_leafs(); it != tree.end_leafs(); ++it) n += tree.isNodeOccupied(*it);
  return n;
}

// The message CheckOctreeFile throws, or "" when the bytes pass.
std::string ErrorOf(const std::string& bytes, OctreeFormat format,
                    const OctreeFileLimits& limits = {}) {
  try {
    static_cast<void>(CheckOctreeFile(bytes, format, "map", limits));
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

// `bytes` with the header's "res" value replaced by `res`.
std::string WithResolution(std::string bytes, const std::string& res) {
  const size_t at = bytes.find("\nres ");
  const size_t end = bytes.find('\n', at + 1);
  return bytes.replace(at + 5, end - at - 5, res);
}

TEST(OctreeFile, WhatOctoMapWritesPasses) {
  octomap::OcTree tree = SampleTree();
  const OctreeFileInfo bt = CheckOctreeFile(Binary(tree), OctreeFormat::kBinary, "map.bt");
  EXPECT_EQ(bt.nodes, static_cast<int64_t>(tree.size()));
  EXPECT_DOUBLE_EQ(bt.resolution, 0.05);
  EXPECT_EQ(bt.depth, 16);
  EXPECT_EQ(bt.occupied_leaves, OccupiedLeaves(tree));
  const OctreeFileInfo ot = CheckOctreeFile(Full(tree), OctreeFormat::kFull, "map.ot");
  EXPECT_EQ(ot.nodes, static_cast<int64_t>(tree.size()));
  EXPECT_EQ(ot.occupied_leaves, OccupiedLeaves(tree));
  // The other format's first line is refused.
  EXPECT_THAT(ErrorOf(Full(tree), OctreeFormat::kBinary), HasSubstr("not an OctoMap .bt file"));
}

TEST(OctreeFile, TruncatedAndHeaderOnlyFilesAreRefused) {
  const octomap::OcTree tree = SampleTree();
  for (const OctreeFormat format : {OctreeFormat::kBinary, OctreeFormat::kFull}) {
    const std::string bytes = format == OctreeFormat::kBinary ? Binary(tree) : Full(tree);
    const size_t data = bytes.find("\ndata\n") + 6;
    ASSERT_NE(data, std::string::npos);
    EXPECT_THAT(ErrorOf(bytes.substr(0, data), format), HasSubstr("truncated"));
    EXPECT_THAT(ErrorOf(bytes.substr(0, data - 3), format), HasSubstr("unknown header keyword"));
    for (size_t n = data; n < bytes.size(); ++n) {
      EXPECT_THAT(ErrorOf(bytes.substr(0, n), format), HasSubstr("truncated")) << n;
    }
    EXPECT_THAT(ErrorOf(bytes + "x", format), HasSubstr("follow the last node"));
    EXPECT_THAT(ErrorOf("", format), HasSubstr("empty"));
  }
}

TEST(OctreeFile, EveryByteFlipIsRefusedOrReadAsExactlyTheCheckedNodes) {
  const octomap::OcTree tree = SampleTree();
  for (const OctreeFormat format : {OctreeFormat::kBinary, OctreeFormat::kFull}) {
    const std::string bytes = format == OctreeFormat::kBinary ? Binary(tree) : Full(tree);
    int refused = 0;
    for (size_t at = 0; at < bytes.size(); ++at) {
      std::string flipped = bytes;
      flipped[at] = static_cast<char>(~flipped[at]);
      OctreeFileInfo info;
      try {
        info = CheckOctreeFile(flipped, format, "map");
      } catch (const std::invalid_argument&) {
        ++refused;
        continue;
      }
      // What passes is a whole tree that OctoMap reads node for node as checked.
      octomap::OcTree parsed(info.resolution);
      std::istringstream in(flipped.substr(info.data_offset));
      if (format == OctreeFormat::kBinary) {
        parsed.readBinaryData(in);
      } else {
        parsed.readData(in);
      }
      EXPECT_EQ(static_cast<int64_t>(parsed.size()), info.nodes) << "byte " << at;
      EXPECT_GE(info.resolution, 0.001);
      EXPECT_LE(info.resolution, 10.0);
    }
    // A flip in the structure (.bt: every data byte; .ot: each node's children byte) is refused;
    // one in an .ot log-odds value is a finite value like any other.
    const int64_t structural = format == OctreeFormat::kBinary
                                   ? static_cast<int64_t>(bytes.size() / 2)
                                   : static_cast<int64_t>(tree.size()) * 9 / 10;
    EXPECT_GT(refused, structural);
  }
}

TEST(OctreeFile, HeaderValuesAreBounded) {
  const octomap::OcTree tree = SampleTree();
  for (const char* res : {"1e-300", "1e300", "0", "-0.05", "nan", "0.05x"}) {
    EXPECT_THAT(ErrorOf(WithResolution(Binary(tree), res), OctreeFormat::kBinary),
                ::testing::AnyOf(HasSubstr("resolution"), HasSubstr("not a number")))
        << res;
  }
  OctreeFileLimits small;
  small.max_nodes = 5;
  EXPECT_THAT(ErrorOf(Binary(tree), OctreeFormat::kBinary, small),
              HasSubstr("more than the limit"));
  small = {};
  small.max_bytes = 100;
  EXPECT_THAT(ErrorOf(Binary(tree), OctreeFormat::kBinary, small), HasSubstr("bytes"));
  octomap::OcTree empty(0.05);
  EXPECT_THAT(ErrorOf(Binary(empty), OctreeFormat::kBinary), HasSubstr("no nodes"));
  octomap::ColorOcTree colour(0.05);
  colour.updateNode(octomap::point3d(0.0f, 0.0f, 0.0f), true);
  EXPECT_THAT(ErrorOf(Full(colour), OctreeFormat::kFull), HasSubstr("holds a ColorOcTree"));
}

TEST(OctreeFile, NodesBelowOctoMapsDepthAndNonFiniteLogOddsAreRefused) {
  // A chain of inner nodes 40 levels deep: OctoMap itself would follow it (and a long enough one
  // overflows the stack); the check stops at level 16.
  std::string chain = "# Octomap OcTree binary file\nid OcTree\nsize 41\nres 0.05\ndata\n";
  for (int level = 0; level < 40; ++level) chain += std::string("\x03\x00", 2);
  chain += std::string("\x02\x00", 2);
  EXPECT_THAT(ErrorOf(chain, OctreeFormat::kBinary), HasSubstr("deeper than OctoMap's 16 levels"));

  std::string ot = Full(SampleTree());
  const size_t data = ot.find("\ndata\n") + 6;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&ot[data], &nan, sizeof(float));
  EXPECT_THAT(ErrorOf(ot, OctreeFormat::kFull), HasSubstr("not finite"));
}

TEST(OctreeFile, OctreeDistanceReadsOnlyCheckedFiles) {
  foresight::testing::TempDir dir;
  const octomap::OcTree tree = SampleTree();
  const std::string good = dir.Write("good.bt", Binary(tree));
  const OctreeDistance loaded(good, Eigen::Isometry3d::Identity(), "maps/good.bt");
  EXPECT_FALSE(loaded.empty());
  EXPECT_TRUE(loaded.IsOccupied(Eigen::Vector3d(1.0, 1.0, 1.0)));
  const std::string bytes = Binary(tree);
  const std::string cut = dir.Write("cut.bt", bytes.substr(0, bytes.size() - 1));
  // Errors name the file as the scene does, not by its server path.
  EXPECT_THAT([&] { OctreeDistance d(cut, Eigen::Isometry3d::Identity(), "maps/cut.bt"); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  ::testing::AllOf(HasSubstr("octree 'maps/cut.bt'"), HasSubstr("truncated"),
                                   ::testing::Not(HasSubstr(dir.path())))));
}

}  // namespace
}  // namespace foresight::planning
