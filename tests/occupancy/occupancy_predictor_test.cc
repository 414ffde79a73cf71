#include "core/occupancy/occupancy_predictor.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <limits>
#include <memory>
#include <new>
#include <random>
#include <stdexcept>
#include <vector>

#include "core/motion/human_model.h"
#include "core/occupancy/occupancy_union.h"
#include "tests/occupancy/test_motions.h"

// Counts operator new calls while g_count_allocations is set, to show that Update does not allocate
// (Eigen allocates through malloc; Update's only Eigen assignment keeps the size, so it does not).
namespace {
std::atomic<bool> g_count_allocations{false};
std::atomic<int64_t> g_allocations{0};
}  // namespace

// Every replaceable form goes through malloc/free, so that no pair mixes this file's versions
// with the runtime's (AddressSanitizer checks new/free pairing). Out of line, so that the
// compiler does not pair an inlined free() with a new-expression and warn.
namespace {
void* CountedAlloc(std::size_t size, std::size_t alignment) {
  if (g_count_allocations.load(std::memory_order_relaxed)) {
    g_allocations.fetch_add(1, std::memory_order_relaxed);
  }
  if (size == 0) size = 1;
  if (alignment <= alignof(std::max_align_t)) return std::malloc(size);
  return std::aligned_alloc(alignment, (size + alignment - 1) / alignment * alignment);
}
void* CountedAllocOrThrow(std::size_t size, std::size_t alignment) {
  if (void* p = CountedAlloc(size, alignment)) return p;
  throw std::bad_alloc();
}
}  // namespace

#define FORESIGHT_TEST_NOINLINE __attribute__((noinline))
FORESIGHT_TEST_NOINLINE void* operator new(std::size_t n) { return CountedAllocOrThrow(n, 1); }
FORESIGHT_TEST_NOINLINE void* operator new[](std::size_t n) { return CountedAllocOrThrow(n, 1); }
FORESIGHT_TEST_NOINLINE void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  return CountedAlloc(n, 1);
}
FORESIGHT_TEST_NOINLINE void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  return CountedAlloc(n, 1);
}
FORESIGHT_TEST_NOINLINE void* operator new(std::size_t n, std::align_val_t a) {
  return CountedAllocOrThrow(n, static_cast<std::size_t>(a));
}
FORESIGHT_TEST_NOINLINE void* operator new[](std::size_t n, std::align_val_t a) {
  return CountedAllocOrThrow(n, static_cast<std::size_t>(a));
}
FORESIGHT_TEST_NOINLINE void* operator new(std::size_t n, std::align_val_t a,
                                           const std::nothrow_t&) noexcept {
  return CountedAlloc(n, static_cast<std::size_t>(a));
}
FORESIGHT_TEST_NOINLINE void* operator new[](std::size_t n, std::align_val_t a,
                                             const std::nothrow_t&) noexcept {
  return CountedAlloc(n, static_cast<std::size_t>(a));
}
FORESIGHT_TEST_NOINLINE void operator delete(void* p) noexcept { std::free(p); }
FORESIGHT_TEST_NOINLINE void operator delete[](void* p) noexcept { std::free(p); }
FORESIGHT_TEST_NOINLINE void operator delete(void* p, std::size_t) noexcept { std::free(p); }
FORESIGHT_TEST_NOINLINE void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
FORESIGHT_TEST_NOINLINE void operator delete(void* p, const std::nothrow_t&) noexcept {
  std::free(p);
}
FORESIGHT_TEST_NOINLINE void operator delete[](void* p, const std::nothrow_t&) noexcept {
  std::free(p);
}
FORESIGHT_TEST_NOINLINE void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
FORESIGHT_TEST_NOINLINE void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
FORESIGHT_TEST_NOINLINE void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}
FORESIGHT_TEST_NOINLINE void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}
FORESIGHT_TEST_NOINLINE void operator delete(void* p, std::align_val_t,
                                             const std::nothrow_t&) noexcept {
  std::free(p);
}
FORESIGHT_TEST_NOINLINE void operator delete[](void* p, std::align_val_t,
                                               const std::nothrow_t&) noexcept {
  std::free(p);
}
#undef FORESIGHT_TEST_NOINLINE

namespace foresight::occupancy {
namespace {

using Volumes = std::vector<std::shared_ptr<const SweptVolume>>;

GridSpec SmallGrid() {
  GridSpec grid;
  grid.origin = Eigen::Vector3d::Zero();
  grid.dims = Eigen::Vector3i(16, 16, 16);
  grid.voxel_size = 0.05;
  return grid;
}

// Class volumes that overlap the way reaching motions do: each is a chain of balls walking away
// from a shared start region.
Volumes RandomVolumes(const GridSpec& grid, int classes, uint64_t seed, double spread = 0.06) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> step(-spread, spread);
  std::uniform_real_distribution<double> radius(0.04, 0.12);
  Volumes volumes;
  for (int m = 0; m < classes; ++m) {
    std::vector<uint8_t> mask(static_cast<size_t>(grid.size()), 0);
    Eigen::Vector3d centre = grid.origin + 0.5 * (grid.max_corner() - grid.origin);
    for (int ball = 0; ball < 12; ++ball) {
      const double r = radius(rng);
      for (int64_t i = 0; i < grid.size(); ++i) {
        if ((grid.Center(i) - centre).norm() <= r) mask[static_cast<size_t>(i)] = 1;
      }
      centre += Eigen::Vector3d(step(rng), step(rng), step(rng));
    }
    std::vector<int64_t> indices;
    for (int64_t i = 0; i < grid.size(); ++i) {
      if (mask[static_cast<size_t>(i)]) indices.push_back(i);
    }
    volumes.push_back(std::make_shared<const SweptVolume>(grid, std::move(indices)));
  }
  return volumes;
}

// p(x) = sum_m p_m 1[x in V_m], straight from the definition.
Eigen::VectorXf Exact(const Volumes& volumes, const Eigen::VectorXd& p) {
  const GridSpec& grid = volumes[0]->grid();
  Eigen::VectorXf out(grid.size());
  for (int64_t i = 0; i < grid.size(); ++i) {
    double sum = 0.0;
    for (size_t m = 0; m < volumes.size(); ++m) {
      if (volumes[m]->Contains(i)) sum += p(static_cast<Eigen::Index>(m));
    }
    out(i) = static_cast<float>(sum);
  }
  return out;
}

std::vector<int64_t> DifferingVoxels(const Eigen::VectorXf& a, const Eigen::VectorXf& b) {
  std::vector<int64_t> out;
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    if (a(i) != b(i)) out.push_back(i);
  }
  return out;
}

// A posterior of one of several kinds, so that full, partial and no-op updates all occur.
Eigen::VectorXd NextPosterior(const Eigen::VectorXd& previous, std::mt19937_64* rng) {
  const int n = static_cast<int>(previous.size());
  std::uniform_int_distribution<int> kind(0, 5);
  std::uniform_int_distribution<int> pick(0, n - 1);
  std::exponential_distribution<double> gamma1(1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Eigen::VectorXd p = previous;
  switch (kind(*rng)) {
    case 0: {  // one-hot
      p.setZero();
      p(pick(*rng)) = 1.0;
      break;
    }
    case 1: {  // move some mass between two classes only
      const int a = pick(*rng);
      const int b = pick(*rng);
      const double moved = u(*rng) * p(a);
      p(a) -= moved;
      p(b) += moved;
      break;
    }
    case 2:  // unchanged
      break;
    default: {  // a fresh dense posterior (Dirichlet(1))
      for (int m = 0; m < n; ++m) p(m) = gamma1(*rng);
      p /= p.sum();
      break;
    }
  }
  return p;
}

TEST(OccupancyPredictor, StartsAtZeroWithTheUnionAsSupport) {
  const GridSpec grid = SmallGrid();
  const Volumes volumes = RandomVolumes(grid, 4, 1);
  const OccupancyPredictor predictor(volumes);
  EXPECT_EQ(predictor.num_classes(), 4);
  EXPECT_EQ(predictor.grid(), grid);
  EXPECT_EQ(predictor.version(), 0u);
  EXPECT_EQ(predictor.values().size(), grid.size());
  EXPECT_EQ(predictor.values().cwiseAbs().maxCoeff(), 0.f);
  std::vector<int64_t> expected;
  for (int64_t i = 0; i < grid.size(); ++i) {
    bool any = false;
    for (const auto& v : volumes) any = any || v->Contains(i);
    if (any) expected.push_back(i);
  }
  EXPECT_EQ(predictor.support(), expected);
  EXPECT_GT(predictor.num_groups(), 4);
  EXPECT_LE(predictor.num_groups(), 15);  // at most 2^4 - 1 non-empty memberships
}

TEST(OccupancyPredictor, IncrementalUpdatesEqualExactRecomputationAndReportExactlyTheChanges) {
  // 24 classes, so that moving mass between two of them changes a small part of the support.
  const GridSpec grid = SmallGrid();
  const Volumes volumes = RandomVolumes(grid, 24, 2, 0.1);
  OccupancyPredictor predictor(volumes);
  std::mt19937_64 rng(3);
  Eigen::VectorXd p = Eigen::VectorXd::Constant(24, 1.0 / 24);
  int partial_updates = 0;
  int empty_updates = 0;
  for (int update = 0; update < 2000; ++update) {
    p = NextPosterior(p, &rng);
    const Eigen::VectorXf before = predictor.values();
    predictor.Update(p);
    const Eigen::VectorXf& after = predictor.values();
    const Eigen::VectorXf exact = Exact(volumes, p);
    ASSERT_LE((after - exact).cwiseAbs().maxCoeff(), 1e-6f) << "update " << update;
    const std::vector<int64_t> differing = DifferingVoxels(before, after);
    ASSERT_EQ(predictor.changed(), differing) << "update " << update;
    ASSERT_EQ(predictor.version(), static_cast<uint64_t>(update + 1));
    ASSERT_EQ(predictor.class_probabilities(), p);
    if (differing.empty()) ++empty_updates;
    if (!differing.empty() && 8 * differing.size() < predictor.support().size()) {
      ++partial_updates;
    }
  }
  // The run exercised no-op and small partial updates (the sorted-gather path), not only full
  // refreshes (the ordered pass).
  EXPECT_GT(empty_updates, 50);
  EXPECT_GT(partial_updates, 20);
}

TEST(OccupancyPredictor, UpdateDoesNotAllocate) {
  const GridSpec grid = SmallGrid();
  const Volumes volumes = RandomVolumes(grid, 24, 14, 0.1);
  OccupancyPredictor predictor(volumes);
  std::mt19937_64 rng(15);
  std::vector<Eigen::VectorXd> posteriors;
  posteriors.reserve(500);
  Eigen::VectorXd p = Eigen::VectorXd::Constant(24, 1.0 / 24);
  for (int k = 0; k < 500; ++k) posteriors.push_back(p = NextPosterior(p, &rng));
  g_allocations = 0;
  g_count_allocations = true;
  for (const Eigen::VectorXd& posterior : posteriors) predictor.Update(posterior);
  predictor.Clear();
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0);
  // The counter does see allocations: a snapshot builds a vector.
  predictor.Update(posteriors.back());
  g_count_allocations = true;
  const OccupancySnapshot snapshot = predictor.Snapshot(1e-6f);
  g_count_allocations = false;
  EXPECT_GT(g_allocations.load(), 0);
}

TEST(OccupancyPredictor, ValuesDoNotDriftOverManyUpdates) {
  // Values are evaluated afresh from the probabilities, so after 20000 updates the field is
  // bit-identical to a predictor that saw only the last posterior.
  const GridSpec grid = SmallGrid();
  const Volumes volumes = RandomVolumes(grid, 8, 4);
  OccupancyPredictor predictor(volumes);
  std::mt19937_64 rng(5);
  Eigen::VectorXd p = Eigen::VectorXd::Constant(8, 1.0 / 8);
  for (int update = 0; update < 20000; ++update) {
    p = NextPosterior(p, &rng);
    predictor.Update(p);
  }
  OccupancyPredictor fresh(volumes);
  fresh.Update(p);
  EXPECT_EQ(DifferingVoxels(predictor.values(), fresh.values()).size(), 0u);
}

TEST(OccupancyPredictor, OneHotPosteriorGivesExactlyThatClassVolume) {
  const GridSpec grid = SmallGrid();
  const Volumes volumes = RandomVolumes(grid, 6, 6);
  OccupancyPredictor predictor(volumes);
  predictor.Update(Eigen::VectorXd::Constant(6, 1.0 / 6));
  for (int m = 0; m < 6; ++m) {
    predictor.Update(Eigen::VectorXd::Unit(6, m));
    for (int64_t i = 0; i < grid.size(); ++i) {
      ASSERT_EQ(predictor.value(i), volumes[static_cast<size_t>(m)]->Contains(i) ? 1.f : 0.f)
          << "class " << m << " voxel " << i;
    }
    const OccupancySnapshot snapshot = predictor.Snapshot(1.f);
    ASSERT_EQ(snapshot.voxels.size(), volumes[static_cast<size_t>(m)]->indices().size());
    for (size_t k = 0; k < snapshot.voxels.size(); ++k) {
      EXPECT_EQ(snapshot.voxels[k].index, volumes[static_cast<size_t>(m)]->indices()[k]);
    }
  }
}

TEST(OccupancyPredictor, RejectsBadPosteriorsAndKeepsItsState) {
  const GridSpec grid = SmallGrid();
  OccupancyPredictor predictor(RandomVolumes(grid, 3, 7));
  Eigen::VectorXd good(3);
  good << 0.2, 0.3, 0.5;
  predictor.Update(good);
  const Eigen::VectorXf values = predictor.values();
  const std::vector<int64_t> changed = predictor.changed();
  const uint64_t version = predictor.version();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<Eigen::VectorXd> bad = {Eigen::VectorXd::Constant(2, 0.5),
                                      Eigen::VectorXd::Constant(4, 0.25), Eigen::VectorXd()};
  for (const Eigen::Vector3d& v : {Eigen::Vector3d(nan, 0.5, 0.5), Eigen::Vector3d(0.5, inf, 0.5),
                                   Eigen::Vector3d(-0.1, 0.6, 0.5), Eigen::Vector3d(0.2, 0.3, 0.4),
                                   Eigen::Vector3d(0.2, 0.3, 0.6), Eigen::Vector3d(0.0, 0.0, 0.0),
                                   Eigen::Vector3d(1.0 / 3, 1.0 / 3, 1.0 / 3 + 1e-5)}) {
    bad.emplace_back(v);
  }
  for (const Eigen::VectorXd& p : bad) {
    EXPECT_THROW(predictor.Update(p), std::invalid_argument) << p.transpose();
    EXPECT_EQ(predictor.values(), values);
    EXPECT_EQ(predictor.changed(), changed);
    EXPECT_EQ(predictor.version(), version);
    EXPECT_EQ(predictor.class_probabilities(), good);
  }
  // Within tolerance is accepted.
  EXPECT_NO_THROW(predictor.Update(Eigen::Vector3d(1.0 / 3, 1.0 / 3, 1.0 / 3 + 1e-7)));
}

TEST(OccupancyPredictor, ConstructorRejectsBadVolumes) {
  const GridSpec grid = SmallGrid();
  EXPECT_THROW(OccupancyPredictor(Volumes{}), std::invalid_argument);
  Volumes with_null = RandomVolumes(grid, 2, 8);
  with_null.push_back(nullptr);
  EXPECT_THROW(OccupancyPredictor{with_null}, std::invalid_argument);
  GridSpec other = grid;
  other.voxel_size = 0.1;
  Volumes mixed = RandomVolumes(grid, 2, 8);
  mixed.push_back(std::make_shared<const SweptVolume>(other, std::vector<int64_t>{1, 2}));
  EXPECT_THROW(OccupancyPredictor{mixed}, std::invalid_argument);
  OccupancyPredictorParams params;
  params.sum_tolerance = -1.0;
  EXPECT_THROW(OccupancyPredictor(RandomVolumes(grid, 2, 8), params), std::invalid_argument);
}

TEST(OccupancyPredictor, ClearZeroesTheFieldAndReportsTheVoxelsThatWereSet) {
  const GridSpec grid = SmallGrid();
  OccupancyPredictor predictor(RandomVolumes(grid, 3, 9));
  predictor.Update(Eigen::Vector3d(0.5, 0.5, 0.0));
  std::vector<int64_t> nonzero;
  for (int64_t i = 0; i < grid.size(); ++i) {
    if (predictor.value(i) != 0.f) nonzero.push_back(i);
  }
  predictor.Clear();
  EXPECT_EQ(predictor.changed(), nonzero);
  EXPECT_EQ(predictor.values().cwiseAbs().maxCoeff(), 0.f);
  EXPECT_EQ(predictor.version(), 2u);
}

TEST(OccupancyPredictor, SnapshotHoldsExactlyTheVoxelsAtOrAboveTheThreshold) {
  const GridSpec grid = SmallGrid();
  OccupancyPredictor predictor(RandomVolumes(grid, 5, 10));
  Eigen::VectorXd p(5);
  p << 0.1, 0.2, 0.3, 0.25, 0.15;
  predictor.Update(p);
  for (const float threshold : {1e-6f, 0.15f, 0.3f, 0.5f, 1.0f}) {
    const OccupancySnapshot s = predictor.Snapshot(threshold);
    EXPECT_EQ(s.version, predictor.version());
    EXPECT_EQ(s.threshold, threshold);
    std::vector<VoxelProbability> expected;
    for (int64_t i = 0; i < grid.size(); ++i) {
      if (predictor.value(i) >= threshold) expected.push_back({i, predictor.value(i)});
    }
    EXPECT_EQ(s.voxels, expected) << "threshold " << threshold;
  }
  EXPECT_THROW((void)predictor.Snapshot(0.f), std::invalid_argument);
  EXPECT_THROW((void)predictor.Snapshot(1.5f), std::invalid_argument);
  EXPECT_THROW((void)predictor.Snapshot(std::numeric_limits<float>::quiet_NaN()),
               std::invalid_argument);
}

TEST(OccupancyPredictor, DeltasKeepAClientSnapshotWithinEpsilonOfTheField) {
  const GridSpec grid = SmallGrid();
  const Volumes volumes = RandomVolumes(grid, 8, 11);
  OccupancyPredictor predictor(volumes);
  std::mt19937_64 rng(12);
  const float threshold = 0.1f;
  const float epsilon = 0.02f;
  OccupancySnapshot view = predictor.Snapshot(threshold);
  Eigen::VectorXd p = Eigen::VectorXd::Constant(8, 1.0 / 8);
  size_t sent = 0;
  size_t full = 0;
  for (int tick = 0; tick < 500; ++tick) {
    p = NextPosterior(p, &rng);
    predictor.Update(p);
    const OccupancySnapshot before = view;
    const OccupancyDelta delta = predictor.Delta(view, epsilon);
    EXPECT_EQ(delta.from_version, view.version);
    EXPECT_EQ(delta.to_version, predictor.version());
    // Every change is needed: it enters, leaves or moves by more than epsilon.
    for (const VoxelProbability& c : delta.changes) {
      const auto held = std::lower_bound(
          before.voxels.begin(), before.voxels.end(), c.index,
          [](const VoxelProbability& v, int64_t index) { return v.index < index; });
      const bool was_in = held != before.voxels.end() && held->index == c.index;
      const bool is_in = c.probability >= threshold;
      ASSERT_EQ(c.probability, predictor.value(c.index));
      ASSERT_TRUE(was_in != is_in ||
                  (was_in && std::abs(c.probability - held->probability) > epsilon));
    }
    ApplyDelta(delta, &view);
    sent += delta.changes.size();
    // The patched view holds exactly the voxels at or above the threshold, each within epsilon.
    const OccupancySnapshot truth = predictor.Snapshot(threshold);
    full += truth.voxels.size();
    ASSERT_EQ(view.version, truth.version);
    ASSERT_EQ(view.voxels.size(), truth.voxels.size()) << "tick " << tick;
    for (size_t k = 0; k < view.voxels.size(); ++k) {
      ASSERT_EQ(view.voxels[k].index, truth.voxels[k].index);
      ASSERT_LE(std::abs(view.voxels[k].probability - truth.voxels[k].probability), epsilon);
    }
  }
  EXPECT_LT(sent, full);  // deltas are smaller than resending snapshots

  // With epsilon 0 the patched view is the snapshot itself.
  predictor.Update(Eigen::VectorXd::Constant(8, 1.0 / 8));
  ApplyDelta(predictor.Delta(view, 0.f), &view);
  EXPECT_EQ(view.voxels, predictor.Snapshot(threshold).voxels);
}

TEST(OccupancyPredictor, DeltaAndApplyDeltaRejectMismatchedInput) {
  const GridSpec grid = SmallGrid();
  OccupancyPredictor predictor(RandomVolumes(grid, 3, 13));
  predictor.Update(Eigen::Vector3d(0.2, 0.3, 0.5));
  OccupancySnapshot view = predictor.Snapshot(0.2f);
  EXPECT_THROW((void)predictor.Delta(view, -1.f), std::invalid_argument);
  EXPECT_THROW((void)predictor.Delta(view, std::numeric_limits<float>::infinity()),
               std::invalid_argument);
  ASSERT_GE(view.voxels.size(), 2u);
  OccupancySnapshot unsorted = view;
  std::swap(unsorted.voxels[0], unsorted.voxels[1]);
  EXPECT_THROW((void)predictor.Delta(unsorted, 0.f), std::invalid_argument);
  OccupancySnapshot below = view;
  below.voxels[0].probability = 0.1f;
  EXPECT_THROW((void)predictor.Delta(below, 0.f), std::invalid_argument);
  OccupancySnapshot outside = view;
  outside.voxels.push_back({grid.size(), 0.5f});
  EXPECT_THROW((void)predictor.Delta(outside, 0.f), std::invalid_argument);

  predictor.Update(Eigen::Vector3d(0.5, 0.3, 0.2));
  const OccupancyDelta delta = predictor.Delta(view, 0.f);
  OccupancySnapshot stale = view;
  stale.version += 1;
  EXPECT_THROW(ApplyDelta(delta, &stale), std::invalid_argument);
  OccupancySnapshot other_threshold = view;
  other_threshold.threshold = 0.3f;
  EXPECT_THROW(ApplyDelta(delta, &other_threshold), std::invalid_argument);
  EXPECT_EQ(other_threshold.voxels, view.voxels);  // unchanged
}

TEST(OccupancyPredictor, WorksOnHumanSweptVolumes) {
  // Two reaches of the human model: the shared start makes a large common group.
  const motion::HumanModel model;
  const GridSpec grid;
  Eigen::VectorXd left_reach = testing::ReachPose();
  left_reach(static_cast<int>(motion::HumanDof::kShoulderZ)) = -0.2;
  const Volumes volumes = {
      std::make_shared<const SweptVolume>(ComputeSweptVolume(
          model, testing::LinearPath(testing::RestPose(), testing::ReachPose(), 10), grid)),
      std::make_shared<const SweptVolume>(ComputeSweptVolume(
          model, testing::LinearPath(testing::RestPose(), left_reach, 10), grid))};
  OccupancyPredictor predictor(volumes);
  EXPECT_EQ(predictor.num_groups(), 3);
  predictor.Update(Eigen::Vector2d(0.25, 0.75));
  const Eigen::VectorXf exact = Exact(volumes, Eigen::Vector2d(0.25, 0.75));
  EXPECT_EQ(predictor.values(), exact);
  // Voxels both classes sweep are certain; the others carry their class's probability.
  for (const int64_t i : predictor.support()) {
    const float expected = volumes[0]->Contains(i) && volumes[1]->Contains(i) ? 1.f
                           : volumes[0]->Contains(i)                          ? 0.25f
                                                                              : 0.75f;
    ASSERT_EQ(predictor.value(i), expected);
  }
}

// The people's union straight from the definition, 1 - prod_i (1 - p_i).
Eigen::VectorXf ExactUnion(const std::vector<const OccupancyPredictor*>& people, int64_t size) {
  Eigen::VectorXf out(size);
  for (int64_t i = 0; i < size; ++i) {
    double free = 1.0;
    for (const OccupancyPredictor* p : people) free *= 1.0 - p->values()(i);
    out(i) = static_cast<float>(1.0 - free);
  }
  return out;
}

TEST(OccupancyUnion, OnePersonIsExactlyTheirFieldAndSeveralTheirUnion) {
  const GridSpec grid = SmallGrid();
  const Volumes volumes = RandomVolumes(grid, 6, 21, 0.08);
  std::vector<std::unique_ptr<OccupancyPredictor>> people;
  people.reserve(3);
  for (int i = 0; i < 3; ++i) people.push_back(std::make_unique<OccupancyPredictor>(volumes));
  OccupancyUnion all(grid, people[0]->support());
  EXPECT_EQ(all.version(), 0u);
  EXPECT_EQ(all.values().size(), grid.size());
  EXPECT_EQ(all.values().cwiseAbs().maxCoeff(), 0.f);
  std::mt19937_64 rng(22);
  std::vector<Eigen::VectorXd> p(3, Eigen::VectorXd::Constant(6, 1.0 / 6));
  std::vector<int64_t> dirty;
  std::vector<int64_t> merged;
  for (int step = 0; step < 300; ++step) {
    // 1, 2 or 3 people in view; each changes its posterior or not.
    const std::size_t n = 1 + static_cast<std::size_t>(step / 100);
    dirty = step % 100 == 0 ? people[0]->support() : std::vector<int64_t>{};
    for (std::size_t i = 0; i < n; ++i) {
      if (rng() % 3 == 0) continue;
      p[i] = NextPosterior(p[i], &rng);
      people[i]->Update(p[i]);
      MergeIndices(dirty, people[i]->changed(), &merged);
      dirty.swap(merged);
    }
    std::vector<const OccupancyField*> fields;
    std::vector<const OccupancyPredictor*> predictors;
    for (std::size_t i = 0; i < n; ++i) {
      fields.push_back(people[i].get());
      predictors.push_back(people[i].get());
    }
    const Eigen::VectorXf before = all.values();
    all.Update(fields, dirty);
    ASSERT_EQ(all.version(), static_cast<uint64_t>(step + 1));
    if (n == 1) {
      ASSERT_EQ(all.values(), people[0]->values()) << "step " << step;
    } else {
      ASSERT_LE((all.values() - ExactUnion(predictors, grid.size())).cwiseAbs().maxCoeff(), 1e-6f)
          << "step " << step;
    }
    ASSERT_EQ(all.changed(), DifferingVoxels(before, all.values())) << "step " << step;
  }
  // Snapshots and deltas work on the union as on one person's field.
  OccupancySnapshot held = all.Snapshot(0.05f);
  for (const VoxelProbability& v : held.voxels) EXPECT_GE(v.probability, 0.05f);
  people[1]->Update(Eigen::VectorXd::Unit(6, 2));
  all.Update({people[0].get(), people[1].get()}, people[0]->support());
  ApplyDelta(all.Delta(held, 0.f), &held);
  EXPECT_EQ(held.voxels, all.Snapshot(0.05f).voxels);
  // Everyone left: the field is 0.
  all.Update({}, people[0]->support());
  EXPECT_EQ(all.values().cwiseAbs().maxCoeff(), 0.f);
}

TEST(OccupancyUnion, RejectsBadInputAndKeepsItsState) {
  const GridSpec grid = SmallGrid();
  const Volumes volumes = RandomVolumes(grid, 3, 23, 0.08);
  OccupancyPredictor person(volumes);
  person.Update(Eigen::VectorXd::Unit(3, 0));
  std::vector<int64_t> support = person.support();
  EXPECT_THROW(OccupancyUnion(grid, {5, 3}), std::invalid_argument);
  EXPECT_THROW(OccupancyUnion(grid, {-1}), std::invalid_argument);
  EXPECT_THROW(OccupancyUnion(grid, {grid.size()}), std::invalid_argument);
  OccupancyUnion all(grid, support);
  EXPECT_THROW(all.Update({&person}, {support[1], support[0]}), std::invalid_argument);
  EXPECT_THROW(all.Update({nullptr}, support), std::invalid_argument);
  GridSpec other = grid;
  other.voxel_size = 0.1;
  OccupancyPredictor elsewhere(RandomVolumes(other, 3, 24, 0.08));
  EXPECT_THROW(all.Update({&person, &elsewhere}, support), std::invalid_argument);
  int64_t off = 0;
  while (std::binary_search(support.begin(), support.end(), off)) ++off;
  EXPECT_THROW(all.Update({&person}, {off}), std::invalid_argument);
  EXPECT_EQ(all.version(), 0u);
  EXPECT_EQ(all.values().cwiseAbs().maxCoeff(), 0.f);
}

}  // namespace
}  // namespace foresight::occupancy
