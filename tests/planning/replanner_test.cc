#include "core/planning/replanner.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <functional>
#include <memory>
#include <stdexcept>

#include "core/planning/scene.h"
#include "tests/testing/robots.h"

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;

bool BitEqual(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return a.size() == b.size() &&
         std::memcmp(a.data(), b.data(), sizeof(double) * static_cast<size_t>(a.size())) == 0;
}

TEST(ReconnectTest, ResamplesEvenlyByArcLengthWithExactEnds) {
  Eigen::MatrixXd path(2, 4);
  path << 0.0, 1.0, 1.0, 3.0,  //
      0.0, 0.0, 2.0, 2.0;      // an L-shaped polyline of length 5
  const Eigen::MatrixXd r = ResampleByArcLength(path, 11);
  ASSERT_EQ(r.cols(), 11);
  for (int t = 1; t < 11; ++t) EXPECT_NEAR((r.col(t) - r.col(t - 1)).norm(), 0.5, 1e-12);
  EXPECT_TRUE(BitEqual(r.col(0), path.col(0)));
  EXPECT_TRUE(BitEqual(r.col(10), path.col(3)));
  EXPECT_NEAR(PathLength(path), 5.0, 1e-12);
  const Eigen::MatrixXd still = ResampleByArcLength(Eigen::MatrixXd::Ones(2, 3), 5);
  EXPECT_TRUE(still.isApprox(Eigen::MatrixXd::Ones(2, 5)));
  EXPECT_THROW(static_cast<void>(ResampleByArcLength(path, 1)), std::invalid_argument);
}

TEST(ReconnectTest, ARobotAtItsGoalStaysThere) {
  // A plan from the goal that loops out (around the person) and back to the goal: the robot at
  // the goal must not be sent round the loop again.
  const int n = 15;
  const Eigen::Vector2d goal(1.0, 0.5);
  Eigen::MatrixXd loop(2, n);
  for (int t = 0; t < n; ++t) {
    const double a = 2.0 * M_PI * t / (n - 1);
    loop(0, t) = goal.x() + 0.3 * std::sin(a);
    loop(1, t) = goal.y() + 0.3 * (1.0 - std::cos(a));
  }
  loop(0, n - 1) = goal.x();
  loop(1, n - 1) = goal.y();
  const Eigen::MatrixXd r = ReconnectPrevious(loop, goal, n);
  for (int t = 0; t < n; ++t) EXPECT_TRUE(BitEqual(r.col(t), goal)) << "waypoint " << t;
}

TEST(ReconnectTest, KeepsTheRestOfThePreviousPlanFromTheRobot) {
  const int n = 21;
  Eigen::MatrixXd previous(2, n);
  for (int t = 0; t < n; ++t) {
    previous(0, t) = t * 0.1;
    previous(1, t) = 0.5 * std::sin(0.15 * t);
  }
  // On the plan (a third of the way): the result is what is left of it.
  const Eigen::Vector2d on = previous.col(7);
  const Eigen::MatrixXd r = ReconnectPrevious(previous, on, n);
  EXPECT_TRUE(BitEqual(r.col(0), on));
  EXPECT_TRUE(BitEqual(r.col(n - 1), previous.col(n - 1)));
  // Every resampled point lies on the previous polyline, after the robot's point.
  for (int t = 0; t < n; ++t) {
    double closest = 1e9;
    for (int s = 7; s + 1 < n; ++s) {
      const Eigen::Vector2d a = previous.col(s), b = previous.col(s + 1);
      const double u = std::clamp((r.col(t) - a).dot(b - a) / (b - a).squaredNorm(), 0.0, 1.0);
      closest = std::min(closest, (a + u * (b - a) - r.col(t)).norm());
    }
    EXPECT_LT(closest, 1e-12) << "waypoint " << t;
  }
  EXPECT_LE(PathLength(r), PathLength(previous.rightCols(n - 7)) + 1e-12);
  // Off the plan: a straight hop to the closest point's segment end, then the old plan.
  const Eigen::Vector2d off(0.55, 1.0);
  const Eigen::MatrixXd hop = ReconnectPrevious(previous, off, n);
  EXPECT_TRUE(BitEqual(hop.col(0), off));
  EXPECT_TRUE(BitEqual(hop.col(n - 1), previous.col(n - 1)));
  for (int t = 0; t < n; ++t) EXPECT_GE(hop(0, t), 0.55 - 1e-12);  // never goes back
  EXPECT_THROW(static_cast<void>(ReconnectPrevious(previous, Eigen::Vector3d::Zero(), n)),
               std::invalid_argument);
}

TEST(ThreadPoolTest, RunsEveryJobOnceAndPropagatesErrors) {
  ThreadPool pool(3);
  EXPECT_EQ(pool.size(), 3);
  for (int round = 0; round < 20; ++round) {
    std::vector<std::atomic<int>> hits(17);
    pool.Run(17, [&](int i) { hits[i]++; });
    for (const auto& h : hits) EXPECT_EQ(h.load(), 1);
  }
  EXPECT_THROW(pool.Run(5,
                        [](int i) {
                          if (i == 3) throw std::runtime_error("job 3");
                        }),
               std::runtime_error);
  int ran = 0;
  ThreadPool single(1);
  single.Run(4, [&](int) { ++ran; });
  EXPECT_EQ(ran, 4);
  EXPECT_THROW(ThreadPool(0), std::invalid_argument);
}

struct Cell {
  Scene scene = LoadScene(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
  std::shared_ptr<const RobotModel> robot =
      std::make_shared<const RobotModel>(MakeRobotModel(scene));
  std::shared_ptr<const SignedDistanceField> sdf =
      std::make_shared<const SignedDistanceField>(BuildSceneDistanceField(scene, *robot));
  TrajectoryCost cost{robot, sdf, CostParams{}};

  std::vector<ReplannerTask> Tasks() const {
    std::vector<ReplannerTask> tasks;
    for (const TaskGoal& g : scene.goals) tasks.push_back({g.name, g.configuration});
    return tasks;
  }
  // Occupancy 1 in a 0.4 m box around where the tool is at the goal of `task`.
  std::shared_ptr<const InterferenceField> FieldAtGoal(int task) const {
    occupancy::GridSpec grid;
    grid.origin = Eigen::Vector3d(-1.0, -2.0, 0.0);
    grid.dims = Eigen::Vector3i(40, 50, 40);
    grid.voxel_size = 0.05;
    const Eigen::Vector3d tool = *scene.goals[task].tool_position_W;
    const Eigen::AlignedBox3d box(tool - Eigen::Vector3d::Constant(0.2),
                                  tool + Eigen::Vector3d::Constant(0.2));
    Eigen::VectorXf v = Eigen::VectorXf::Zero(grid.size());
    for (int64_t i = 0; i < grid.size(); ++i) v[i] = box.contains(grid.Center(i)) ? 1.0f : 0.0f;
    return std::make_shared<const InterferenceField>(grid, std::move(v));
  }
};

const Cell& TheCell() {
  static const Cell* cell = new Cell();
  return *cell;
}

ReplannerParams FastParams() {
  ReplannerParams p;
  p.stomp.waypoints = 32;
  p.stomp.iterations = 25;
  p.stomp.rollouts = 8;
  p.stomp.reused_rollouts = 4;
  p.stomp.duration = 4.0;
  p.tick_duration = 0.5;
  p.threads = 2;
  p.seed = 11;
  return p;
}

TEST(MultiTaskReplannerTest, IsDeterministicWhateverTheThreads) {
  const Cell& cell = TheCell();
  const auto field = cell.FieldAtGoal(0);
  ReplannerParams p = FastParams();
  MultiTaskReplanner a(cell.cost, cell.Tasks(), cell.scene.start, p);
  p.threads = 1;
  MultiTaskReplanner b(cell.cost, cell.Tasks(), cell.scene.start, p);
  for (int tick = 0; tick < 3; ++tick) {
    const TickResult ra = a.Tick(field);
    const TickResult rb = b.Tick(field);
    ASSERT_EQ(ra.tasks.size(), 2u);
    EXPECT_EQ(ra.best_task, rb.best_task);
    EXPECT_TRUE(BitEqual(ra.executed_to, rb.executed_to));
    for (size_t k = 0; k < ra.tasks.size(); ++k) {
      EXPECT_EQ(ra.tasks[k].result.trajectory, rb.tasks[k].result.trajectory);
      EXPECT_EQ(ra.tasks[k].result.rng_seed, rb.tasks[k].result.rng_seed);
    }
    // Different tasks and ticks draw different noise.
    EXPECT_NE(ra.tasks[0].result.rng_seed, ra.tasks[1].result.rng_seed);
  }
}

TEST(MultiTaskReplannerTest, AGivenBatchRunnerPlansEveryTaskWithTheSameResult) {
  const Cell& cell = TheCell();
  const auto field = cell.FieldAtGoal(0);
  const ReplannerParams p = FastParams();
  MultiTaskReplanner own(cell.cost, cell.Tasks(), cell.scene.start, p);
  int batches = 0;
  // Runs the batch backwards on the calling thread: order and thread must not matter.
  BatchRunner backwards = [&](int count, const std::function<void(int)>& job) {
    ++batches;
    for (int i = count - 1; i >= 0; --i) job(i);
  };
  MultiTaskReplanner given(cell.cost, cell.Tasks(), cell.scene.start, p, backwards);
  for (int tick = 0; tick < 2; ++tick) {
    const TickResult a = own.Tick(field);
    const TickResult b = given.Tick(field);
    EXPECT_EQ(a.best_task, b.best_task);
    EXPECT_TRUE(BitEqual(a.executed_to, b.executed_to));
    for (size_t k = 0; k < a.tasks.size(); ++k) {
      EXPECT_EQ(a.tasks[k].result.trajectory, b.tasks[k].result.trajectory);
    }
  }
  EXPECT_EQ(batches, 2);
}

TEST(MultiTaskReplannerTest, PlansStartAtTheExecutedConfigurationAndTheCheapestTaskWins) {
  const Cell& cell = TheCell();
  const auto field = cell.FieldAtGoal(1);
  MultiTaskReplanner planner(cell.cost, cell.Tasks(), cell.scene.start, FastParams());
  Eigen::VectorXd expected_start = cell.scene.start;
  for (int tick = 0; tick < 4; ++tick) {
    const TickResult r = planner.Tick(field);
    EXPECT_EQ(r.tick, tick);
    EXPECT_TRUE(BitEqual(r.start, expected_start));
    ASSERT_GE(r.best_task, 0) << r.message;
    for (const TaskPlan& plan : r.tasks) {
      EXPECT_TRUE(BitEqual(plan.result.trajectory.col(0), expected_start)) << plan.name;
      EXPECT_NEAR(
          plan.breakdown.total,
          cell.cost.WithInterference(field).Evaluate(plan.result.trajectory, plan.result.dt).total,
          1e-9 * (1.0 + plan.breakdown.total));
    }
    // The winner is the least-cost executable task.
    for (const TaskPlan& plan : r.tasks) {
      if (plan.executable()) {
        EXPECT_LE(r.tasks[r.best_task].breakdown.total, plan.breakdown.total);
      }
    }
    // One tick of the winner's timed trajectory was executed, and the next plans start there with
    // its velocity.
    const TaskPlan& best = r.tasks[r.best_task];
    ASSERT_TRUE(best.executable()) << best.invalid_reason();
    EXPECT_TRUE(BitEqual(best.trajectory.positions.col(0), r.start));
    EXPECT_TRUE(BitEqual(best.trajectory.velocities.col(0), r.start_velocity));
    Eigen::VectorXd along(r.start.size());
    Eigen::VectorXd velocity;
    best.trajectory.Sample(FastParams().tick_duration, along, &velocity);
    EXPECT_TRUE(BitEqual(r.executed_to, along));
    EXPECT_TRUE(BitEqual(r.executed_velocity, velocity));
    EXPECT_TRUE(BitEqual(planner.configuration(), r.executed_to));
    EXPECT_TRUE(BitEqual(planner.velocity(), r.executed_velocity));
    expected_start = r.executed_to;
  }
}

TEST(MultiTaskReplannerTest, NaiveModeIgnoresTheFieldAndPredictedModeAvoidsIt) {
  const Cell& cell = TheCell();
  ReplannerParams p = FastParams();
  p.mode = InterferenceMode::kNaive;
  MultiTaskReplanner naive(cell.cost, cell.Tasks(), cell.scene.start, p);
  MultiTaskReplanner blind(cell.cost, cell.Tasks(), cell.scene.start, p);
  const TickResult first = naive.Tick(cell.FieldAtGoal(0));
  const TickResult no_field = blind.Tick(nullptr);
  ASSERT_GE(first.best_task, 0);
  EXPECT_EQ(first.best_task, no_field.best_task);
  for (size_t k = 0; k < first.tasks.size(); ++k) {
    EXPECT_EQ(first.tasks[k].result.trajectory, no_field.tasks[k].result.trajectory);
    EXPECT_EQ(first.tasks[k].breakdown.interference, 0.0);
  }
  // Fill the naive choice's goal with the person's predicted occupancy: the predicted-mode
  // planner takes the other task.
  const int naive_choice = first.best_task;
  p.mode = InterferenceMode::kPredicted;
  MultiTaskReplanner predicted(cell.cost, cell.Tasks(), cell.scene.start, p);
  const TickResult r = predicted.Tick(cell.FieldAtGoal(naive_choice));
  ASSERT_GE(r.best_task, 0) << r.message;
  EXPECT_NE(r.best_task, naive_choice) << r.message;
  EXPECT_GT(r.tasks[naive_choice].breakdown.interference, 0.0);
}

TEST(MultiTaskReplannerTest, ReachesTheGoalAtTheNominalSpeed) {
  const Cell& cell = TheCell();
  ReplannerParams p = FastParams();
  MultiTaskReplanner planner(cell.cost, {cell.Tasks()[0]}, cell.scene.start, p);
  bool reached = false;
  int ticks = 0;
  while (!reached && ticks < 20) {
    const TickResult r = planner.Tick(nullptr);
    ASSERT_EQ(r.best_task, 0) << r.message;
    EXPECT_TRUE(r.tasks[0].executable()) << r.message;
    reached = r.goal_reached;
    ++ticks;
  }
  EXPECT_TRUE(reached);
  // 4 s at 0.5 s per tick, give or take the detours STOMP takes.
  EXPECT_GE(ticks, 6);
  EXPECT_LE(ticks, 12);
  EXPECT_TRUE(BitEqual(planner.configuration(), planner.task(0).goal));
}

// Nothing per joint is sized for the PR2: the default parameters plan a 6-joint arm, with the
// noise its description sets per joint (the default where it sets none), and the PR2 keeps the
// noise its description gives.
TEST(MultiTaskReplannerTest, DefaultParametersFollowTheRobotsJoints) {
  if (testing::SharedRobotsDir().empty()) GTEST_SKIP() << "no ../shared/robots";
  RobotLoadOptions robots;
  robots.search_path = testing::TestRobotPath();
  const Scene scene =
      LoadScene(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/ur3e_two_cups.json", robots);
  const auto robot = std::make_shared<const RobotModel>(MakeRobotModel(scene));
  ASSERT_EQ(robot->dof(), 6);
  EXPECT_TRUE(robot->noise_stddev().isApprox(Eigen::VectorXd::Constant(6, kDefaultRotaryNoise)));
  const auto sdf =
      std::make_shared<const SignedDistanceField>(BuildSceneDistanceField(scene, *robot));
  const TrajectoryCost cost(robot, sdf, CostParams{});
  ReplannerParams p;
  p.stomp.iterations = 10;
  MultiTaskReplanner planner(cost, {{scene.goals[0].name, scene.goals[0].configuration}},
                             scene.start, p);
  const TickResult r = planner.Tick(nullptr);
  ASSERT_EQ(r.tasks.size(), 1u);
  EXPECT_EQ(r.tasks[0].result.trajectory.rows(), 6);
  EXPECT_EQ(r.executed_to.size(), 6);
  EXPECT_TRUE(r.executed_to.allFinite());

  const Eigen::VectorXd& pr2 = TheCell().robot->noise_stddev();
  ASSERT_EQ(pr2.size(), 7);
  EXPECT_DOUBLE_EQ(pr2[0], 0.25);
  EXPECT_DOUBLE_EQ(pr2[6], 0.35);
}

TEST(MultiTaskReplannerTest, ARobotAtItsGoalKeepsHoldingItOverFurtherTicks) {
  const Cell& cell = TheCell();
  // Both tasks, and a person at the other goal: nothing should tempt the robot away.
  MultiTaskReplanner planner(cell.cost, cell.Tasks(), cell.scene.start, FastParams());
  const auto field = cell.FieldAtGoal(1);
  int ticks = 0;
  TickResult r;
  do {
    r = planner.Tick(field);
    ++ticks;
  } while (!r.goal_reached && ticks < 20);
  ASSERT_TRUE(r.goal_reached) << r.message;
  const int task = r.best_task;
  const Eigen::VectorXd goal = planner.task(task).goal;
  for (int more = 0; more < 10; ++more) {
    const TickResult again = planner.Tick(field);
    ASSERT_EQ(again.best_task, task) << "tick " << more << ": " << again.message;
    EXPECT_TRUE(again.goal_reached) << again.message;
    EXPECT_TRUE(BitEqual(again.executed_to, goal)) << "tick " << more;
    EXPECT_EQ(again.tasks[task].breakdown.length, 0.0) << again.message;
  }
}

TEST(MultiTaskReplannerTest, ThePathLengthTermDoesNotLockTheRobotOnItsTask) {
  const Cell& cell = TheCell();
  // The robot is at the goal of task 0, the nearest possible; the other task is a long way off.
  const Eigen::VectorXd at_goal = cell.scene.goals[0].configuration;
  MultiTaskReplanner free(cell.cost, cell.Tasks(), at_goal, FastParams());
  const TickResult stay = free.Tick(nullptr);
  ASSERT_EQ(stay.best_task, 0) << stay.message;
  EXPECT_GT(stay.tasks[1].breakdown.length, 0.0);
  // The person reaches into that goal: the robot gives it up for the longer free motion.
  MultiTaskReplanner planner(cell.cost, cell.Tasks(), at_goal, FastParams());
  const TickResult r = planner.Tick(cell.FieldAtGoal(0));
  ASSERT_EQ(r.best_task, 1) << r.message;
  EXPECT_GT(r.tasks[1].breakdown.length, r.tasks[0].breakdown.length);
  EXPECT_FALSE(BitEqual(r.executed_to, at_goal));
}

TEST(MultiTaskReplannerTest, CancelledTicksReportIt) {
  const Cell& cell = TheCell();
  MultiTaskReplanner planner(cell.cost, cell.Tasks(), cell.scene.start, FastParams());
  std::atomic<bool> cancel{true};
  Termination t;
  t.cancel = &cancel;
  const TickResult r = planner.Tick(nullptr, t);
  for (const TaskPlan& plan : r.tasks) {
    EXPECT_EQ(plan.result.status, StompStatus::kCancelled);
    EXPECT_EQ(plan.result.iterations, 0);
  }
  // The straight-line seeds cross the table: nothing valid, the robot holds.
  if (r.best_task < 0) {
    EXPECT_TRUE(BitEqual(r.executed_to, cell.scene.start));
    EXPECT_THAT(r.message, HasSubstr("holding"));
  }
}

TEST(MultiTaskReplannerTest, RejectsBadSetups) {
  const Cell& cell = TheCell();
  const ReplannerParams p = FastParams();
  EXPECT_THAT([&] { MultiTaskReplanner r(cell.cost, {}, cell.scene.start, p); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("no tasks")));
  std::vector<ReplannerTask> tasks = cell.Tasks();
  tasks[1].goal[3] = 0.5;
  EXPECT_THAT([&] { MultiTaskReplanner r(cell.cost, tasks, cell.scene.start, p); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  HasSubstr("goal of task 'cup2': r_elbow_flex_joint")));
  tasks = cell.Tasks();
  tasks[1].name = tasks[0].name;
  EXPECT_THROW(MultiTaskReplanner(cell.cost, tasks, cell.scene.start, p), std::invalid_argument);
  EXPECT_THROW(MultiTaskReplanner(cell.cost, cell.Tasks(), Eigen::VectorXd::Zero(6), p),
               std::invalid_argument);
  ReplannerParams bad = p;
  bad.tick_duration = 0.0;
  EXPECT_THROW(MultiTaskReplanner(cell.cost, cell.Tasks(), cell.scene.start, bad),
               std::invalid_argument);
  bad = p;
  bad.stomp.stddev = {0.1};
  EXPECT_THAT([&] { MultiTaskReplanner r(cell.cost, cell.Tasks(), cell.scene.start, bad); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("stddev")));
}

}  // namespace
}  // namespace foresight::planning
