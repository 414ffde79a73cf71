#include "core/occupancy/octomap_export.h"

#include <gtest/gtest.h>
#include <octomap/OcTree.h>

#include <cmath>
#include <fstream>
#include <iterator>
#include <limits>
#include <memory>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace foresight::occupancy {
namespace {

std::string TempPath(const std::string& name) { return ::testing::TempDir() + "/" + name; }

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// A few thousand voxels with probabilities spread over [0, 1], including the values OctoMap's
// default clamping would distort and both ends.
std::vector<VoxelProbability> SomeVoxels(const GridSpec& grid) {
  std::mt19937_64 rng(21);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::vector<VoxelProbability> voxels;
  const float special[] = {0.f, 1e-4f, 0.02f, 0.1f, 0.5f, 0.9f, 0.98f, 0.999f, 1.f};
  int k = 0;
  for (int64_t i = 17; i < grid.size(); i += 29) {
    const float p = k < 9 ? special[k] : u(rng);
    voxels.push_back({i, p});
    ++k;
  }
  return voxels;
}

std::unique_ptr<octomap::OcTree> ReadFull(std::istream& in) {
  std::unique_ptr<octomap::AbstractOcTree> tree(octomap::AbstractOcTree::read(in));
  EXPECT_NE(tree, nullptr);
  EXPECT_NE(dynamic_cast<octomap::OcTree*>(tree.get()), nullptr);
  if (dynamic_cast<octomap::OcTree*>(tree.get()) == nullptr) return nullptr;
  return std::unique_ptr<octomap::OcTree>(static_cast<octomap::OcTree*>(tree.release()));
}

octomap::OcTreeNode* Find(const octomap::OcTree& tree, const Eigen::Vector3d& p) {
  return tree.search(p.x(), p.y(), p.z());
}

void ExpectUnknownElsewhere(const octomap::OcTree& tree, const GridSpec& grid,
                            const std::vector<VoxelProbability>& voxels) {
  std::vector<uint8_t> listed(static_cast<size_t>(grid.size()), 0);
  for (const VoxelProbability& v : voxels) listed[static_cast<size_t>(v.index)] = 1;
  for (int64_t i = 0; i < grid.size(); ++i) {
    if (!listed[static_cast<size_t>(i)]) {
      ASSERT_EQ(Find(tree, grid.Center(i)), nullptr) << "voxel " << i << " should be unknown";
    }
  }
  // And beyond the grid.
  EXPECT_EQ(Find(tree, grid.max_corner() + Eigen::Vector3d::Constant(0.3)), nullptr);
  EXPECT_EQ(Find(tree, grid.origin - Eigen::Vector3d::Constant(0.3)), nullptr);
}

TEST(OctomapExport, FullTreeFileKeepsEveryProbability) {
  const GridSpec grid;
  const std::vector<VoxelProbability> voxels = SomeVoxels(grid);
  const std::string path = TempPath("occupancy_full.ot");
  WriteOctomapFile(path, grid, voxels);

  std::unique_ptr<octomap::AbstractOcTree> read(octomap::AbstractOcTree::read(path));
  ASSERT_NE(read, nullptr);
  const auto* tree = dynamic_cast<const octomap::OcTree*>(read.get());
  ASSERT_NE(tree, nullptr);
  EXPECT_DOUBLE_EQ(tree->getResolution(), grid.voxel_size);
  EXPECT_EQ(tree->getNumLeafNodes(), voxels.size());
  for (const VoxelProbability& v : voxels) {
    const octomap::OcTreeNode* node = Find(*tree, grid.Center(v.index));
    ASSERT_NE(node, nullptr) << "voxel " << v.index;
    EXPECT_NEAR(node->getOccupancy(), v.probability, 1e-5) << "voxel " << v.index;
    // The leaf is the grid's voxel: its centre is the voxel centre.
    const octomap::OcTreeKey key = tree->coordToKey(octomap::point3d(
        static_cast<float>(grid.Center(v.index).x()), static_cast<float>(grid.Center(v.index).y()),
        static_cast<float>(grid.Center(v.index).z())));
    const octomap::point3d c = tree->keyToCoord(key);
    EXPECT_NEAR((Eigen::Vector3d(c.x(), c.y(), c.z()) - grid.Center(v.index)).norm(), 0.0, 1e-5);
  }
  ExpectUnknownElsewhere(*tree, grid, voxels);
}

TEST(OctomapExport, SerializedBytesAreTheFileAndReadBack) {
  const GridSpec grid;
  const std::vector<VoxelProbability> voxels = SomeVoxels(grid);
  for (const OctomapFormat format : {OctomapFormat::kFull, OctomapFormat::kBinary}) {
    const std::string path =
        TempPath(format == OctomapFormat::kFull ? "occupancy_bytes.ot" : "occupancy_bytes.bt");
    WriteOctomapFile(path, grid, voxels);
    const std::string bytes = SerializeOctomap(grid, voxels, format);
    EXPECT_EQ(ReadFile(path), bytes);
    EXPECT_GT(bytes.size(), 100u);
  }
  std::istringstream in(SerializeOctomap(grid, voxels, OctomapFormat::kFull));
  const std::unique_ptr<octomap::OcTree> tree = ReadFull(in);
  ASSERT_NE(tree, nullptr);
  for (const VoxelProbability& v : voxels) {
    const octomap::OcTreeNode* node = Find(*tree, grid.Center(v.index));
    ASSERT_NE(node, nullptr);
    EXPECT_NEAR(node->getOccupancy(), v.probability, 1e-5);
  }
}

TEST(OctomapExport, OctomapDefaultClampingWouldDistortTheProbabilities) {
  // The trap the widened thresholds avoid (service.md P15): with OctoMap's defaults 0.02 reads
  // back as 0.1192.
  const GridSpec grid;
  const std::vector<VoxelProbability> voxels = {{100, 0.02f}, {200, 0.995f}};
  OctomapExportParams defaults;
  defaults.clamping_min = 0.1192;
  defaults.clamping_max = 0.971;
  std::istringstream in(SerializeOctomap(grid, voxels, OctomapFormat::kFull, defaults));
  const std::unique_ptr<octomap::OcTree> tree = ReadFull(in);
  ASSERT_NE(tree, nullptr);
  EXPECT_NEAR(Find(*tree, grid.Center(100))->getOccupancy(), 0.1192, 1e-4);
  EXPECT_NEAR(Find(*tree, grid.Center(200))->getOccupancy(), 0.971, 1e-4);
}

TEST(OctomapExport, BinaryTreeKeepsOccupancyAtTheConfiguredThreshold) {
  const GridSpec grid;
  const std::vector<VoxelProbability> voxels = SomeVoxels(grid);
  for (const double threshold : {0.5, 0.3}) {
    OctomapExportParams params;
    params.occupancy_threshold = threshold;
    const std::string path = TempPath("occupancy_binary.bt");
    WriteOctomapFile(path, grid, voxels, params);
    octomap::OcTree tree(path);  // reads .bt
    ASSERT_GT(tree.size(), 0u);
    EXPECT_DOUBLE_EQ(tree.getResolution(), grid.voxel_size);
    int occupied = 0;
    for (const VoxelProbability& v : voxels) {
      const octomap::OcTreeNode* node = Find(tree, grid.Center(v.index));
      ASSERT_NE(node, nullptr) << "voxel " << v.index;
      EXPECT_EQ(tree.isNodeOccupied(node), v.probability >= threshold)
          << "voxel " << v.index << " p " << v.probability << " threshold " << threshold;
      occupied += tree.isNodeOccupied(node) ? 1 : 0;
    }
    EXPECT_GT(occupied, 100);
    EXPECT_LT(occupied, static_cast<int>(voxels.size()) - 100);
    ExpectUnknownElsewhere(tree, grid, voxels);
  }
}

TEST(OctomapExport, SweptVolumeExportsItsMembersAsOccupied) {
  const GridSpec grid;
  std::vector<int64_t> indices;
  for (int64_t i = 1000; i < 1800; ++i) indices.push_back(i);  // a slab, so pruning happens
  const SweptVolume volume(grid, indices);
  const std::string bt = TempPath("volume.bt");
  WriteOctomapFile(bt, volume);
  octomap::OcTree binary(bt);
  std::istringstream in(SerializeOctomap(volume, OctomapFormat::kFull, 0.8f));
  const std::unique_ptr<octomap::OcTree> full = ReadFull(in);
  ASSERT_NE(full, nullptr);
  std::vector<VoxelProbability> as_voxels;
  for (const int64_t i : indices) {
    const octomap::OcTreeNode* b = Find(binary, grid.Center(i));
    ASSERT_NE(b, nullptr);
    EXPECT_TRUE(binary.isNodeOccupied(b));
    EXPECT_NEAR(Find(*full, grid.Center(i))->getOccupancy(), 0.8, 1e-5);
    as_voxels.push_back({i, 1.f});
  }
  ExpectUnknownElsewhere(binary, grid, as_voxels);
}

TEST(OctomapExport, EmptySetGivesAnEmptyTree) {
  const GridSpec grid;
  std::istringstream in(SerializeOctomap(grid, {}, OctomapFormat::kFull));
  const std::unique_ptr<octomap::OcTree> tree = ReadFull(in);
  ASSERT_NE(tree, nullptr);
  EXPECT_EQ(tree->size(), 0u);
  const std::string path = TempPath("empty.bt");
  WriteOctomapFile(path, grid, {});
  octomap::OcTree binary(path);
  EXPECT_EQ(binary.size(), 0u);
}

TEST(OctomapExport, RejectsBadInput) {
  const GridSpec grid;
  const auto rejects = [&](const std::vector<VoxelProbability>& voxels,
                           const OctomapExportParams& params) {
    EXPECT_THROW((void)SerializeOctomap(grid, voxels, OctomapFormat::kFull, params),
                 std::invalid_argument);
  };
  const OctomapExportParams ok;
  rejects({{-1, 0.5f}}, ok);
  rejects({{grid.size(), 0.5f}}, ok);
  rejects({{3, 0.5f}, {7, 0.2f}, {3, 0.5f}}, ok);
  rejects({{3, std::numeric_limits<float>::quiet_NaN()}}, ok);
  rejects({{3, 1.5f}}, ok);
  rejects({{3, -0.1f}}, ok);
  OctomapExportParams p;
  p.occupancy_threshold = 1e-7;  // below clamping_min
  rejects({}, p);
  p = {};
  p.clamping_max = 1.0;
  rejects({}, p);
  p = {};
  p.clamping_min = std::numeric_limits<double>::quiet_NaN();
  rejects({}, p);
  GridSpec bad = grid;
  bad.voxel_size = 0.0;
  EXPECT_THROW((void)SerializeOctomap(bad, {}, OctomapFormat::kFull), std::invalid_argument);
  EXPECT_THROW(WriteOctomapFile(TempPath("occupancy.txt"), grid, {}), std::invalid_argument);
  EXPECT_THROW(WriteOctomapFile(TempPath("no/such/dir/occupancy.ot"), grid, {}),
               std::runtime_error);
}

}  // namespace
}  // namespace foresight::occupancy
