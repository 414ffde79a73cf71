// Occupancy benchmarks: the per-tick refresh of the predicted occupancy p(x | xi) on the default
// 40 x 40 x 40 grid with 8 classes of human swept volumes, against full recomputations measured in
// the same run, and the one-off swept-volume build per class. Class motions are the per-class mean
// of the authors' iros8 recordings when ../shared/data is present, otherwise synthetic reaches
// (labelled as such in the output).
//
//   occupancy_bench [--benchmark_filter=...]
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "core/motion/human_model.h"
#include "core/motion/library.h"
#include "core/occupancy/occupancy_predictor.h"
#include "core/occupancy/swept_volume.h"

namespace foresight::occupancy {
namespace {

constexpr int kClasses = 8;
constexpr int kPosteriors = 512;

// Reaches from a rest posture to 8 goals, 100 postures each, when no recordings are at hand.
std::vector<Eigen::MatrixXd> SyntheticMotions() {
  Eigen::VectorXd rest(motion::kHumanDof);
  rest << -0.1, -1.6, 0.75, 1.5708, 0.0, 0.0, 0.0, 1.468, -0.236, -0.023, 0.07, 0.342;
  std::vector<Eigen::MatrixXd> motions;
  for (int m = 0; m < kClasses; ++m) {
    // Goals on a 2 x 4 grid: near/far row, left-to-right column.
    const int row_index = m / 4;
    const double row = row_index;
    const double col = m % 4;
    Eigen::VectorXd goal = rest;
    goal(3) += 0.1 * col - 0.15;  // pelvis yaw
    goal(4) = 0.1 + 0.05 * row;   // torso lean
    goal(7) = 0.5 + 0.1 * col;    // shoulder X
    goal(8) = -0.3 + 0.25 * col;  // shoulder Z
    goal(9) = -0.4 + 0.3 * row;   // shoulder Y
    goal(10) = 0.11;              // arm stretch
    goal(11) = 0.5 + 0.1 * m;     // elbow
    Eigen::MatrixXd path(motion::kHumanDof, 100);
    for (int c = 0; c < 100; ++c) {
      const double s = 0.5 - 0.5 * std::cos(M_PI * c / 99.0);  // ease in and out
      path.col(c) = (1.0 - s) * rest + s * goal;
    }
    motions.push_back(path);
  }
  return motions;
}

struct Fixture {
  motion::HumanModel model;
  GridSpec grid;  // the default 40^3 grid of 0.05 m voxels
  std::string source;
  std::vector<Eigen::MatrixXd> motions;  // per class, 12 x 100
  std::vector<std::shared_ptr<const SweptVolume>> volumes;
  std::vector<Eigen::VectorXd> posteriors;  // a smooth stream, every class changing every tick

  Fixture() {
    const std::string dir = std::string(FORESIGHT_DATA_DIR) + "/iros8";
    if (std::filesystem::exists(dir)) {
      const motion::MotionLibrary library = motion::LoadLibrary(dir);
      for (const motion::MotionClass& c : library.classes) {
        Eigen::MatrixXd mean = Eigen::MatrixXd::Zero(motion::kHumanDof, 100);
        for (const motion::Trajectory& t : c.trajectories) {
          mean += motion::ResampleUniform(t, 100).q;
        }
        motions.push_back(mean / static_cast<double>(c.trajectories.size()));
      }
      source = "per-class mean of the iros8 recordings";
    } else {
      motions = SyntheticMotions();
      source = "SYNTHETIC reaches (no ../shared/data)";
    }
    for (const Eigen::MatrixXd& m : motions) {
      volumes.push_back(std::make_shared<const SweptVolume>(ComputeSweptVolume(model, m, grid)));
    }
    std::mt19937_64 rng(42);
    std::normal_distribution<double> step(0.0, 0.3);
    Eigen::VectorXd logits = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(volumes.size()));
    for (int k = 0; k < kPosteriors; ++k) {
      for (Eigen::Index m = 0; m < logits.size(); ++m) logits(m) += step(rng);
      const Eigen::VectorXd e = (logits.array() - logits.maxCoeff()).exp().matrix();
      posteriors.push_back(e / e.sum());
    }
  }
};

const Fixture& GetFixture() {
  static const Fixture* fixture = new Fixture();
  return *fixture;
}

void Describe(benchmark::State& state, const Fixture& f) {
  int64_t voxels = 0;
  for (const auto& v : f.volumes) voxels += v->size();
  state.counters["class_voxels"] = static_cast<double>(voxels);
  state.SetLabel(f.source);
}

// What a session does every tick: OccupancyPredictor::Update with the new posterior.
void BM_Refresh_Incremental(benchmark::State& state) {
  const Fixture& f = GetFixture();
  OccupancyPredictor predictor(f.volumes);
  size_t k = 0;
  size_t changed = 0;
  for (auto _ : state) {
    predictor.Update(f.posteriors[k++ % f.posteriors.size()]);
    changed += predictor.changed().size();
    benchmark::DoNotOptimize(predictor.values().data());
  }
  Describe(state, f);
  state.counters["support"] = static_cast<double>(predictor.support().size());
  state.counters["groups"] = predictor.num_groups();
  state.counters["changed_per_tick"] =
      static_cast<double>(changed) / static_cast<double>(state.iterations());
}
BENCHMARK(BM_Refresh_Incremental)->Unit(benchmark::kMicrosecond);

// Baseline 1: the dense definition, every voxel of the grid times every class.
void BM_Refresh_DenseRecompute(benchmark::State& state) {
  const Fixture& f = GetFixture();
  Eigen::VectorXf values(f.grid.size());
  size_t k = 0;
  for (auto _ : state) {
    const Eigen::VectorXd& p = f.posteriors[k++ % f.posteriors.size()];
    for (int64_t i = 0; i < f.grid.size(); ++i) {
      double sum = 0.0;
      for (size_t m = 0; m < f.volumes.size(); ++m) {
        if (f.volumes[m]->Contains(i)) sum += p(static_cast<Eigen::Index>(m));
      }
      values(i) = static_cast<float>(sum);
    }
    benchmark::DoNotOptimize(values.data());
  }
  Describe(state, f);
}
BENCHMARK(BM_Refresh_DenseRecompute)->Unit(benchmark::kMicrosecond);

// Baseline 2: clear the field and add each class's weight over its voxel list.
void BM_Refresh_SparseRecompute(benchmark::State& state) {
  const Fixture& f = GetFixture();
  Eigen::VectorXf values = Eigen::VectorXf::Zero(f.grid.size());
  size_t k = 0;
  for (auto _ : state) {
    const Eigen::VectorXd& p = f.posteriors[k++ % f.posteriors.size()];
    values.setZero();
    for (size_t m = 0; m < f.volumes.size(); ++m) {
      const float w = static_cast<float>(p(static_cast<Eigen::Index>(m)));
      for (const int64_t i : f.volumes[m]->indices()) values(i) += w;
    }
    benchmark::DoNotOptimize(values.data());
  }
  Describe(state, f);
}
BENCHMARK(BM_Refresh_SparseRecompute)->Unit(benchmark::kMicrosecond);

// Update plus the client-facing change list (Delta at threshold 0.05, epsilon 0.01) and patch.
void BM_Refresh_WithDelta(benchmark::State& state) {
  const Fixture& f = GetFixture();
  OccupancyPredictor predictor(f.volumes);
  predictor.Update(f.posteriors[0]);
  OccupancySnapshot view = predictor.Snapshot(0.05f);
  size_t k = 1;
  size_t sent = 0;
  for (auto _ : state) {
    predictor.Update(f.posteriors[k++ % f.posteriors.size()]);
    const OccupancyDelta delta = predictor.Delta(view, 0.01f);
    sent += delta.changes.size();
    ApplyDelta(delta, &view);
  }
  Describe(state, f);
  state.counters["delta_voxels_per_tick"] =
      static_cast<double>(sent) / static_cast<double>(state.iterations());
}
BENCHMARK(BM_Refresh_WithDelta)->Unit(benchmark::kMicrosecond);

// Training-time cost: the swept volumes of all 8 classes, from 100-posture motions and from the
// authors' 10 postures per motion.
void BM_SweptVolumes_8Classes(benchmark::State& state) {
  const Fixture& f = GetFixture();
  const int postures = static_cast<int>(state.range(0));
  std::vector<Eigen::MatrixXd> paths;
  for (const Eigen::MatrixXd& m : f.motions) {
    Eigen::MatrixXd p(motion::kHumanDof, postures);
    for (int c = 0; c < postures; ++c) p.col(c) = m.col(c * (m.cols() - 1) / (postures - 1));
    paths.push_back(p);
  }
  for (auto _ : state) {
    for (const Eigen::MatrixXd& p : paths) {
      const SweptVolume v = ComputeSweptVolume(f.model, p, f.grid);
      benchmark::DoNotOptimize(v.indices().data());
    }
  }
  state.SetLabel(f.source);
}
BENCHMARK(BM_SweptVolumes_8Classes)->Arg(100)->Arg(10)->Unit(benchmark::kMillisecond);

// Prints the console table, then the refresh ratios from the same run (wall and CPU time: the
// machine may be shared).
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  RatioReporter() : ConsoleReporter(OO_Tabular) {}  // plain text: the output is often logged

  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const Run& run : runs) {
      if (run.error_occurred || run.run_type != Run::RT_Iteration) continue;
      const double unit = benchmark::GetTimeUnitMultiplier(run.time_unit);
      times_[run.benchmark_name()] = {run.GetAdjustedRealTime() / unit,
                                      run.GetAdjustedCPUTime() / unit};
    }
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    const auto it = times_.find("BM_Refresh_Incremental");
    if (it == times_.end()) return;
    const Times& inc = it->second;
    std::printf(
        "\nrefresh per tick (8 classes, 40^3 grid): incremental %.1f us wall, %.1f us CPU "
        "(goal <= 500 us)\n",
        inc.wall * 1e6, inc.cpu * 1e6);
    for (const char* baseline : {"BM_Refresh_DenseRecompute", "BM_Refresh_SparseRecompute"}) {
      const auto b = times_.find(baseline);
      if (b == times_.end()) continue;
      std::printf("  %s / incremental = %.1fx wall, %.1fx CPU (%.1f us wall)\n", baseline,
                  b->second.wall / inc.wall, b->second.cpu / inc.cpu, b->second.wall * 1e6);
    }
  }

 private:
  struct Times {
    double wall = 0.0;  // s per iteration
    double cpu = 0.0;   // s per iteration
  };
  std::map<std::string, Times> times_;
};

}  // namespace
}  // namespace foresight::occupancy

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  foresight::occupancy::RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}
