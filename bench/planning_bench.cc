// Planning benchmarks on the paper's table-top scene (scenes/pr2_two_cups.json) with a synthetic
// interference field: one cost evaluation of a trajectory and one STOMP plan (50 iterations),
// both with the default StompParams waypoints (32), each against a baseline measured in the same
// run (the same work without the interference term), and one replanning tick (K = 2 tasks in
// parallel) against the same tick on one thread. Ratios are reported as the counter
// "x_baseline". `foresight bench tick` times whole session ticks (prediction included).
//
//   cmake --build <dir> --target planning_bench && <dir>/bench/planning_bench
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <string>

#include "core/planning/replanner.h"
#include "core/planning/robot_stomp_cost.h"
#include "core/planning/scene.h"
#include "core/planning/stomp.h"
#include "core/planning/trajectory_cost.h"

namespace foresight::planning {
namespace {

struct World {
  Scene scene;
  std::shared_ptr<const RobotModel> robot;
  std::shared_ptr<const SignedDistanceField> sdf;
  std::shared_ptr<const InterferenceField> field;
  Eigen::VectorXd goal;
};

// A smooth blob of predicted occupancy where the person's right arm would sweep towards the
// table (between the right shoulder and the table centre), values in [0, 1].
std::shared_ptr<const InterferenceField> SyntheticField() {
  occupancy::GridSpec grid;  // 2 x 2 x 2 m at 0.05 m around the table
  grid.origin = Eigen::Vector3d(-1.0, -2.0, 0.0);
  grid.dims = Eigen::Vector3i(40, 40, 40);
  grid.voxel_size = 0.05;
  const Eigen::Vector3d shoulder(0.226, -1.349, 1.238);
  const Eigen::Vector3d reach(0.15, -0.75, 0.85);
  Eigen::VectorXf v = Eigen::VectorXf::Zero(grid.size());
  for (int64_t i = 0; i < grid.size(); ++i) {
    const Eigen::Vector3d c = grid.Center(i);
    const Eigen::Vector3d axis = reach - shoulder;
    const double s = std::clamp((c - shoulder).dot(axis) / axis.squaredNorm(), 0.0, 1.0);
    const double d = (c - (shoulder + s * axis)).norm();
    const double value = std::exp(-0.5 * d * d / (0.12 * 0.12));
    v[i] = value > 0.05 ? static_cast<float>(value) : 0.0f;
  }
  return std::make_shared<const InterferenceField>(grid, std::move(v));
}

const World& TheWorld() {
  static const World* world = [] {
    auto* w = new World;
    w->scene = LoadScene(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
    w->robot = std::make_shared<const RobotModel>(MakeRobotModel(w->scene));
    w->sdf =
        std::make_shared<const SignedDistanceField>(BuildSceneDistanceField(w->scene, *w->robot));
    w->field = SyntheticField();
    w->goal = w->robot->UnwrapNear(w->scene.goals[w->scene.GoalIndex("cup2")].configuration,
                                   w->scene.start);
    return w;
  }();
  return *world;
}

// Seconds per benchmark iteration of each baseline, filled when the baseline runs (registered
// before the benchmark it serves).
std::map<std::string, double>& Baselines() {
  static std::map<std::string, double> baselines;
  return baselines;
}

template <typename Body>
void Measure(benchmark::State& state, const std::string& baseline, bool is_baseline, Body body) {
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) body();
  const double per_iteration =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() /
      static_cast<double>(state.iterations());
  if (is_baseline) {
    Baselines()[baseline] = per_iteration;
  } else if (Baselines().count(baseline) == 1) {
    state.counters["x_baseline"] = per_iteration / Baselines()[baseline];
  }
}

TrajectoryCost MakeCost(bool interference) {
  const World& w = TheWorld();
  CostParams params;
  if (!interference) params.interference_weight = 0.0;
  return TrajectoryCost(w.robot, w.sdf, params, interference ? w.field : nullptr);
}

void CostEvaluation(benchmark::State& state, bool interference) {
  const World& w = TheWorld();
  const TrajectoryCost cost = MakeCost(interference);
  StompParams params;
  const Stomp stomp(WithRobotNoise(params, *w.robot), w.robot->lower_limits(),
                    w.robot->upper_limits());
  const Eigen::MatrixXd traj = stomp.StraightLine(w.scene.start, w.goal);
  CostWorkspace ws;
  Eigen::VectorXd state_costs(traj.cols());
  CostBreakdown b;
  Measure(state, "cost", !interference, [&] {
    b = cost.Evaluate(traj, stomp.dt(), ws, state_costs);
    benchmark::DoNotOptimize(b);
  });
  state.SetItemsProcessed(state.iterations() * traj.cols());  // waypoints
  state.counters["waypoints"] = static_cast<double>(traj.cols());
  state.counters["interference"] = b.interference;
}

void BM_CostEvaluationNoInterference(benchmark::State& state) { CostEvaluation(state, false); }
void BM_CostEvaluation(benchmark::State& state) { CostEvaluation(state, true); }

void StompPlan(benchmark::State& state, bool interference) {
  const World& w = TheWorld();
  const TrajectoryCost cost = MakeCost(interference);
  StompParams params;  // 32 waypoints, 10 new + 5 reused rollouts
  params.iterations = 50;
  const Stomp stomp(WithRobotNoise(params, *w.robot), w.robot->lower_limits(),
                    w.robot->upper_limits());
  const Eigen::MatrixXd seed = stomp.StraightLine(w.scene.start, w.goal);
  RobotStompCost adapter(cost);
  StompWorkspace ws;
  StompResult result;
  Measure(state, "stomp", !interference, [&] {
    stomp.SolveInto(seed, adapter, Termination{}, ws, SolveOptions{}, &result);
    benchmark::ClobberMemory();
  });
  state.counters["iterations"] = result.iterations;
  state.counters["valid"] = result.valid ? 1.0 : 0.0;
  state.counters["cost"] = result.cost;
  state.counters["seed_cost"] = result.seed_cost;
}

void BM_StompPlanNoInterference(benchmark::State& state) { StompPlan(state, false); }
void BM_StompPlan(benchmark::State& state) { StompPlan(state, true); }

// One replanning tick from the scene's start: K = 2 tasks (both cups), 50 iterations and 32
// waypoints each, the two STOMPs on a 2-thread pool (the target: median <= 10 ms).
void ReplannerTick(benchmark::State& state, int threads) {
  const World& w = TheWorld();
  ReplannerParams params;
  params.stomp.iterations = 50;
  params.threads = threads;
  const TrajectoryCost cost = MakeCost(true);
  std::vector<ReplannerTask> tasks;
  for (const TaskGoal& g : w.scene.goals) tasks.push_back({g.name, g.configuration});
  int best = -1;
  Measure(state, "tick", threads == 1, [&] {
    state.PauseTiming();
    MultiTaskReplanner planner(cost, tasks, w.scene.start, params);
    state.ResumeTiming();
    const TickResult r = planner.Tick(w.field);
    best = r.best_task;
    benchmark::ClobberMemory();
  });
  state.counters["tasks"] = static_cast<double>(tasks.size());
  state.counters["best_task"] = best;
}

void BM_ReplannerTickOneThread(benchmark::State& state) { ReplannerTick(state, 1); }
void BM_ReplannerTick(benchmark::State& state) { ReplannerTick(state, 2); }

BENCHMARK(BM_CostEvaluationNoInterference)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CostEvaluation)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StompPlanNoInterference)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_StompPlan)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ReplannerTickOneThread)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ReplannerTick)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace foresight::planning

BENCHMARK_MAIN();
