// `foresight bench tick`: times full PlanningSession ticks (classifier updates from streamed
// poses, occupancy refresh, K STOMPs) and prints one JSON object on stdout.
#include <time.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "client/command.h"
#include "client/progress.h"
#include "client/robot_path.h"
#include "core/common/stats.h"
#include "core/model/bundle.h"
#include "core/model/training.h"
#include "core/motion/synth.h"
#include "core/planning/inverse_kinematics.h"
#include "core/planning/scene.h"
#include "core/planning/trajectory_cost.h"
#include "core/session/session.h"

namespace foresight::client {
namespace {

struct BenchTickOptions {
  int tasks = 2;
  int iterations = 50;
  int waypoints = planning::StompParams{}.waypoints;
  int ticks = 200;
  int warmup = 10;
  int threads = planning::ReplannerParams{}.threads;
  int episode_ticks = 16;
  uint64_t seed = 1;
  bool json = false;
  std::string scene;
  std::string robot;
  std::string robot_path;
  std::string model;
};

using Clock = std::chrono::steady_clock;

constexpr double kPi = 3.14159265358979323846;

double CpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// The robots --robot names: the two-cups table with each arm (scenes/).
const std::map<std::string, std::string>& RobotScenes() {
  static const std::map<std::string, std::string> scenes = {{"pr2", "pr2_two_cups.json"},
                                                            {"panda", "panda_two_cups.json"},
                                                            {"ur3e", "ur3e_two_cups.json"},
                                                            {"iiwa14", "iiwa14_two_cups.json"}};
  return scenes;
}

// A scene of scenes/: the source tree's (FORESIGHT_SCENES_DIR, so a build run where it was built
// needs no flag), else ./scenes, else the installed copy.
std::string DefaultScene(const std::string& name = "pr2_two_cups.json") {
  std::error_code ec;
  for (const std::filesystem::path& dir :
       {std::filesystem::path(FORESIGHT_SCENES_DIR), std::filesystem::path("scenes"),
        std::filesystem::path("/usr/share/foresight/scenes")}) {
    if (std::filesystem::is_regular_file(dir / name, ec)) return (dir / name).string();
  }
  throw std::runtime_error("cannot find the default scene " + name + "; pass --scene FILE");
}

// Human motions streamed into the session: a small synthetic library (also the training data of
// the default model).
motion::MotionLibrary PoseLibrary(uint64_t seed) {
  motion::SynthParams sp;
  sp.classes = 4;
  sp.per_class = 6;
  sp.seed = seed;
  return motion::SynthesizeLibrary(sp);
}

std::shared_ptr<const model::MotionModel> DefaultModel(const motion::MotionLibrary& library) {
  model::TrainingParams tp;
  tp.gmm.components = 4;
  tp.threads = 2;
  tp.classifier.calibrate = false;  // the work a tick does does not depend on it
  ProgressBar bar("training a small synthetic model");
  auto trained = model::TrainMotionModel(
      library, tp,
      [&](int done, int total, const std::string& what) { bar.Update(done, total, what); });
  bar.Finish();
  return trained;
}

// K tasks: the scene goals in order, then variants of them (task k >= goals uses goal k % goals):
// the goal's tool position moved by 5 cm in a direction that turns with k, reached by IK seeded at
// the goal and accepted only collision-free; when IK finds nothing, the goal configuration with
// every joint nudged by +-0.05 rad (kept within limits and collision-free).
std::vector<planning::ReplannerTask> MakeTasks(const session::PlanningWorld& world, int count) {
  const planning::Scene& scene = world.scene;
  if (scene.goals.empty()) throw std::invalid_argument("scene '" + scene.name + "' has no goals");
  const planning::RobotModel& robot = *world.robot;
  const planning::TrajectoryCost cost(world.robot, world.sdf, planning::CostParams{});
  planning::CostWorkspace ws;
  const auto valid = [&](const Eigen::VectorXd& q) { return cost.IsValid(q, ws); };
  std::vector<planning::ReplannerTask> tasks;
  const int goals = static_cast<int>(scene.goals.size());
  for (int k = 0; k < count; ++k) {
    const planning::TaskGoal& goal = scene.goals[static_cast<size_t>(k % goals)];
    if (k < goals) {
      tasks.push_back({goal.name, goal.configuration});
      continue;
    }
    const int variant = k / goals;
    const double angle = 2.0 * kPi * (variant - 1) / 6.0 + 0.5 * (k % goals);
    const Eigen::Isometry3d X_WT = robot.TipPose(goal.configuration);
    planning::IkTarget target;
    target.p_W = X_WT.translation() + 0.05 * Eigen::Vector3d(std::cos(angle), std::sin(angle),
                                                             0.3 * ((variant % 2) ? 1 : -1));
    target.tool_axis_W = Eigen::Vector3d(X_WT.linear().col(0));
    planning::IkParams ik;
    ik.seed = static_cast<uint64_t>(k) + 1;
    const planning::IkResult r = planning::SolveIk(robot, target, goal.configuration, ik, valid);
    Eigen::VectorXd q;
    if (r.success) {
      q = r.q;
    } else {
      q = goal.configuration;
      for (int j = 0; j < robot.dof(); ++j) {
        const double step = ((j + variant) % 2 ? 0.05 : -0.05);
        q[j] = std::clamp(q[j] + step, robot.lower_limits()[j], robot.upper_limits()[j]);
      }
      if (!valid(q)) {
        throw std::runtime_error("cannot make task " + std::to_string(k) + " from goal '" +
                                 goal.name + "' (IK failed and the nudged goal collides)");
      }
    }
    tasks.push_back({goal.name + "+" + std::to_string(variant), q});
  }
  return tasks;
}

double Mean(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x;
  return v.empty() ? std::nan("") : s / static_cast<double>(v.size());
}

struct Samples {
  std::vector<double> wall, cpu, prediction, occupancy, planning;
  int valid_ticks = 0;
  int pose_ticks = 0;  // timed ticks that took new poses
  int episodes = 0;
};

// Runs warmup + ticks session ticks. An episode is one session from the scene's start with a new
// human motion (the motions in turn) streamed in at its recorded times; it ends when the robot
// reaches its goal or after episode_ticks ticks, so every timed tick plans real motions. Session
// construction is not timed; each timed tick covers the AddPose calls since the previous tick
// and the Tick itself.
Samples Run(const BenchTickOptions& o, const session::SessionConfig& base,
            const motion::MotionLibrary& poses) {
  // Interleave the classes: motion m of class c at position m * classes + c.
  std::vector<const motion::Trajectory*> order;
  const size_t per_class = poses.classes.front().trajectories.size();
  for (size_t m = 0; m < per_class; ++m) {
    for (const motion::MotionClass& c : poses.classes) {
      if (m < c.trajectories.size()) order.push_back(&c.trajectories[m]);
    }
  }
  Samples s;
  ProgressBar bar("bench tick");
  const int total = o.warmup + o.ticks;
  int done = 0;
  const double tau = base.planner.tick_duration;
  while (done < total) {
    session::PlanningSession session(base);
    const motion::Trajectory& motion = *order[static_cast<size_t>(s.episodes) % order.size()];
    ++s.episodes;
    Eigen::Index next = 0;
    for (int i = 0; i < o.episode_ticks && done < total; ++i) {
      const double time = tau * i;
      const Clock::time_point w0 = Clock::now();
      const double c0 = CpuSeconds();
      while (next < motion.q.cols() && motion.time[next] <= time) {
        (void)session.AddPose(motion.time[next], motion.q.col(next));
        ++next;
      }
      const session::SessionTick tick = session.Tick(time);
      const double cpu = CpuSeconds() - c0;
      const double wall = std::chrono::duration<double>(Clock::now() - w0).count();
      if (done >= o.warmup) {
        s.wall.push_back(1e3 * wall);
        s.cpu.push_back(1e3 * cpu);
        s.prediction.push_back(1e3 * tick.prediction_seconds);
        s.occupancy.push_back(1e3 * tick.occupancy_seconds);
        s.planning.push_back(1e3 * tick.planning_seconds);
        s.valid_ticks += tick.plan.best_task >= 0 ? 1 : 0;
        s.pose_ticks += tick.prediction_seconds > 0.0 ? 1 : 0;
      }
      ++done;
      if (done % 10 == 0 || done == total) bar.Update(done, total, "");
      if (tick.plan.goal_reached) break;
    }
  }
  bar.Finish();
  return s;
}

std::string JsonString(const std::string& text) {
  std::ostringstream out;
  out << '"';
  for (const char ch : text) {
    if (ch == '"' || ch == '\\') {
      out << '\\' << ch;
    } else if (static_cast<unsigned char>(ch) < 0x20) {
      out << "\\u" << std::hex << std::setw(4) << std::setfill('0') << static_cast<int>(ch)
          << std::dec << std::setfill(' ');
    } else {
      out << ch;
    }
  }
  out << '"';
  return out.str();
}

// One TrajectoryCost evaluation of a W-waypoint straight line from the scene's start to `goal`,
// microseconds: as STOMP costs a noisy rollout (along the chords between waypoints) and a
// candidate (sampled between waypoints in joint space), with no human term.
struct CostTiming {
  double rollout_us = 0.0;
  double candidate_us = 0.0;
};
CostTiming TimeCost(const session::PlanningWorld& world, const Eigen::VectorXd& goal,
                    int waypoints) {
  const planning::TrajectoryCost cost(world.robot, world.sdf, planning::CostParams{});
  const Eigen::VectorXd& start = world.scene.start;
  Eigen::MatrixXd line(world.robot->dof(), waypoints);
  for (int t = 0; t < waypoints; ++t) {
    line.col(t) = start + (goal - start) * (static_cast<double>(t) / (waypoints - 1));
  }
  auto ws = std::make_unique<planning::CostWorkspace>();  // large: off the stack
  Eigen::VectorXd state(waypoints);
  const auto time = [&](planning::SegmentCheck check) {
    constexpr int kRepeats = 2000;
    double sink = 0.0;
    const auto begin = std::chrono::steady_clock::now();
    for (int i = 0; i < kRepeats; ++i) sink += cost.Evaluate(line, 0.1, *ws, state, check).total;
    const double us =
        std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - begin).count();
    return std::isfinite(sink) ? us / kRepeats : std::nan("");
  };
  CostTiming out;
  out.rollout_us = time(planning::SegmentCheck::kChords);
  out.candidate_us = time(planning::SegmentCheck::kSampled);
  return out;
}

int RunBenchTick(const BenchTickOptions& o) {
  const std::string scene_path =
      !o.scene.empty() ? o.scene
                       : DefaultScene(RobotScenes().at(o.robot.empty() ? "pr2" : o.robot));
  std::cerr << "scene: " << scene_path << "\n";
  const std::shared_ptr<const session::PlanningWorld> world =
      session::BuildPlanningWorld(planning::LoadScene(scene_path, RobotLoading(o.robot_path)));
  std::cerr << "robot: " << world->robot->description().name << ", " << world->robot->dof()
            << " DoF, " << world->robot->spheres().size() << " collision spheres\n";
  const motion::MotionLibrary poses = PoseLibrary(o.seed);
  std::shared_ptr<const model::MotionModel> model;
  if (o.model.empty()) {
    model = DefaultModel(poses);
  } else {
    model = model::ReadBundleFile(o.model);
  }
  std::cerr << "model: " << (o.model.empty() ? "synthetic (in-process)" : o.model) << ", "
            << model->num_classes() << " classes\n";

  session::SessionConfig config;
  config.model = model;
  config.world = world;
  config.tasks = MakeTasks(*world, o.tasks);
  config.planner.mode = planning::InterferenceMode::kPredicted;
  config.planner.stomp.iterations = o.iterations;
  config.planner.stomp.waypoints = o.waypoints;
  config.planner.threads = o.threads;
  config.planner.seed = o.seed;
  std::cerr << "tasks:";
  for (const planning::ReplannerTask& t : config.tasks) std::cerr << " " << t.name;
  std::cerr << "\n";

  const Samples s = Run(o, config, poses);
  const CostTiming cost = TimeCost(*world, config.tasks.front().goal, o.waypoints);
  const double sphere_waypoints =
      static_cast<double>(o.waypoints) * static_cast<double>(world->robot->spheres().size());
  std::array<double, 3> load{std::nan(""), std::nan(""), std::nan("")};
  if (std::FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf %lf %lf", &load[0], &load[1], &load[2]) != 3) load.fill(std::nan(""));
    std::fclose(f);
  }
  const auto num = [](double v) {
    std::ostringstream out;
    if (std::isfinite(v)) {
      out << std::fixed << std::setprecision(3) << v;
    } else {
      out << "null";
    }
    return out.str();
  };
  std::ostringstream j;
  j << "{\"benchmark\": \"tick\", \"scene\": " << JsonString(world->scene.name)
    << ", \"robot\": " << JsonString(world->robot->description().name)
    << ", \"dof\": " << world->robot->dof() << ", \"spheres\": " << world->robot->spheres().size()
    << ", \"model\": " << JsonString(o.model.empty() ? "synthetic" : o.model)
    << ", \"tasks\": " << o.tasks << ", \"iterations\": " << o.iterations
    << ", \"waypoints\": " << o.waypoints << ", \"rollouts\": " << config.planner.stomp.rollouts
    << ", \"reused_rollouts\": " << config.planner.stomp.reused_rollouts
    << ", \"threads\": " << o.threads
    << ", \"hardware_threads\": " << std::thread::hardware_concurrency()
    << ", \"ticks\": " << s.wall.size() << ", \"warmup\": " << o.warmup
    << ", \"episodes\": " << s.episodes << ", \"valid_ticks\": " << s.valid_ticks
    << ", \"pose_ticks\": " << s.pose_ticks
    << ", \"median_ms\": " << num(common::Percentile(s.wall, 0.5))
    << ", \"p99_ms\": " << num(common::Percentile(s.wall, 0.99))
    << ", \"mean_ms\": " << num(Mean(s.wall))
    << ", \"min_ms\": " << num(common::Percentile(s.wall, 0.0))
    << ", \"max_ms\": " << num(common::Percentile(s.wall, 1.0))
    << ", \"cpu_median_ms\": " << num(common::Percentile(s.cpu, 0.5))
    << ", \"cpu_p99_ms\": " << num(common::Percentile(s.cpu, 0.99))
    << ", \"cpu_mean_ms\": " << num(Mean(s.cpu))
    << ", \"prediction_median_ms\": " << num(common::Percentile(s.prediction, 0.5))
    << ", \"prediction_mean_ms\": " << num(Mean(s.prediction))
    << ", \"occupancy_median_ms\": " << num(common::Percentile(s.occupancy, 0.5))
    << ", \"planning_median_ms\": " << num(common::Percentile(s.planning, 0.5))
    << ", \"planning_p99_ms\": " << num(common::Percentile(s.planning, 0.99))
    << ", \"rollout_cost_us\": " << num(cost.rollout_us)
    << ", \"candidate_cost_us\": " << num(cost.candidate_us)
    << ", \"rollout_cost_ns_per_sphere_waypoint\": "
    << num(1e3 * cost.rollout_us / sphere_waypoints) << ", \"load_average\": [" << num(load[0])
    << ", " << num(load[1]) << ", " << num(load[2]) << "]}";
  if (o.json) {
    std::cout << j.str() << "\n";
  } else {
    std::cout << "tick: median " << num(common::Percentile(s.wall, 0.5)) << " ms, p99 "
              << num(common::Percentile(s.wall, 0.99)) << " ms, cpu median "
              << num(common::Percentile(s.cpu, 0.5)) << " ms over " << s.wall.size()
              << " ticks (K=" << o.tasks << ", N=" << o.iterations << ", W=" << o.waypoints << ")\n"
              << "cost: " << num(cost.rollout_us) << " us a rollout ("
              << num(1e3 * cost.rollout_us / sphere_waypoints) << " ns per sphere and waypoint), "
              << num(cost.candidate_us) << " us a candidate\n";
  }
  return kExitOk;
}

}  // namespace

CommandRunner RegisterBenchTick(CLI::App& app) {
  auto o = std::make_shared<BenchTickOptions>();
  CLI::App* bench = app.add_subcommand("bench", "Benchmarks of the online loop.");
  bench->require_subcommand(1);
  CLI::App* cmd = bench->add_subcommand(
      "tick",
      "Time full PlanningSession ticks: human poses streamed in between ticks (classifier), "
      "occupancy refresh, and K STOMPs of N iterations on W waypoints. The default model is "
      "trained in-process on a small SYNTHETIC library (the poses streamed come from it too); "
      "tasks beyond the scene's goals are IK variants of them (tool moved 5 cm). Progress on "
      "stderr; with --json one JSON object (median_ms, p99_ms, cpu_*_ms, per-stage medians, and "
      "the cost of one evaluation of a W-waypoint start-to-goal line as a rollout and as a "
      "candidate, per collision sphere too) on stdout.");
  cmd->add_option("--tasks", o->tasks, "K: tasks (STOMPs) per tick")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  cmd->add_option("--iterations", o->iterations, "N: STOMP iterations per task per tick")
      ->capture_default_str()
      ->check(CLI::Range(0, 10000));
  cmd->add_option("--waypoints", o->waypoints, "W: waypoints per trajectory")
      ->capture_default_str()
      ->check(CLI::Range(7, 4096));
  cmd->add_option("--ticks", o->ticks, "T: timed ticks")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000));
  cmd->add_option("--warmup", o->warmup, "Untimed ticks first")
      ->capture_default_str()
      ->check(CLI::Range(0, 1000000));
  cmd->add_option("--threads", o->threads, "Threads running the K STOMPs")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  cmd->add_option("--episode-ticks", o->episode_ticks,
                  "Ticks per session before a fresh one starts (also ends at the goal)")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000));
  cmd->add_option("--seed", o->seed, "Seed of the planner and the synthetic data")
      ->capture_default_str();
  std::string robots;
  for (const auto& [name, file] : RobotScenes()) robots += (robots.empty() ? "" : ", ") + name;
  cmd->add_option(
         "--robot", o->robot,
         "Robot at the two-cups table (scenes/<robot>_two_cups.json): " + robots + " (default pr2)")
      ->check(CLI::IsMember([] {
        std::vector<std::string> names;
        for (const auto& [name, file] : RobotScenes()) names.push_back(name);
        return names;
      }()));
  cmd->add_option("--scene", o->scene, "Scene file (default: the --robot's two-cups scene)")
      ->check(CLI::ExistingFile)
      ->excludes("--robot");
  AddRobotPathOption(cmd, &o->robot_path);
  cmd->add_option("--model", o->model, "Model bundle (default: a small synthetic one trained now)")
      ->check(CLI::ExistingFile);
  cmd->add_flag("--json", o->json, "Print one JSON object on stdout");
  return [o] { return RunBenchTick(*o); };
}

}  // namespace foresight::client
