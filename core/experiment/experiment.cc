#include "core/experiment/experiment.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/common/clock.h"
#include "core/common/demand.h"
#include "core/common/hash.h"
#include "core/common/parallel_for.h"
#include "core/model/recognizer.h"
#include "core/motion/human_model.h"
#include "core/occupancy/occupancy_predictor.h"
#include "core/occupancy/swept_volume.h"
#include "core/planning/interference_field.h"
#include "core/planning/inverse_kinematics.h"
#include "core/planning/trajectory_cost.h"
#include "core/prediction/classifier.h"

namespace foresight::experiment {
namespace {

using Clock = std::chrono::steady_clock;

[[noreturn]] void Invalid(const std::string& what) { throw std::invalid_argument(what); }

// The planner seed of run `salt` of an experiment seeded `base`: the salt-th splitmix64 output.
uint64_t Mix(uint64_t base, uint64_t salt) {
  return common::SplitMix64(base + common::kSplitMix64Increment * salt);
}

// common::ParallelFor with a progress that takes the finished count only.
void ParallelFor(int count, int threads, const std::function<void(int)>& progress,
                 const std::function<void(int)>& task) {
  common::ParallelProgress each;
  if (progress) each = [&progress](int done, int) { progress(done); };
  common::ParallelFor(count, threads, each, task);
}

void CheckCommon(const CommonParams& p, const planning::Scene& scene) {
  std::ostringstream msg;
  if (p.steps < 1)
    msg << "steps must be >= 1, got " << p.steps;
  else if (p.held_out < 1)
    msg << "held_out must be >= 1, got " << p.held_out;
  else if (!(p.frame_period > 0.0 && std::isfinite(p.frame_period)))
    msg << "frame_period must be positive and finite, got " << p.frame_period << " s";
  else if (p.threads < 1)
    msg << "threads must be >= 1, got " << p.threads;
  else if (std::abs(scene.human_frame.yaw) > 1e-9)
    msg << "scene '" << scene.name << "': human_frame yaw " << scene.human_frame.yaw
        << " rad is not supported (the model's voxel grid is axis-aligned)";
  if (!msg.str().empty()) Invalid(msg.str());
}

// Session-clock time of sample i of a streamed motion, s from its first sample.
double SampleTime(const motion::Trajectory& t, int i, double frame_period) {
  return t.timed ? t.time[i] - t.time[0] : i * frame_period;
}

std::string MotionName(const motion::MotionLibrary& library, int c, int j) {
  const motion::Trajectory& t = library.classes[c].trajectories[j];
  return library.classes[c].name + "/" +
         (t.source.empty() ? "trajectory " + std::to_string(j) : t.source);
}

// The library without the held-out (class, trajectory) pairs.
motion::MotionLibrary Without(const motion::MotionLibrary& library,
                              const std::vector<std::pair<int, int>>& held) {
  motion::MotionLibrary out;
  out.path = library.path;
  out.synthetic = library.synthetic;
  for (size_t c = 0; c < library.classes.size(); ++c) {
    motion::MotionClass mc;
    mc.name = library.classes[c].name;
    for (size_t j = 0; j < library.classes[c].trajectories.size(); ++j) {
      const bool out_of_training =
          std::find(held.begin(), held.end(),
                    std::make_pair(static_cast<int>(c), static_cast<int>(j))) != held.end();
      if (!out_of_training) mc.trajectories.push_back(library.classes[c].trajectories[j]);
    }
    out.classes.push_back(std::move(mc));
  }
  return out;
}

// Trains the model on `training`; untimed motions last frame_period per sample, so that the
// classifier's nominal speed matches the way they are streamed. With p.calibrate the posterior
// is calibrated on the training library, as every served model is.
std::shared_ptr<const model::MotionModel> Train(const motion::MotionLibrary& training,
                                                const CommonParams& p) {
  model::TrainingParams tp = p.training;
  tp.classifier.frame_period = p.frame_period;
  tp.classifier.calibrate = p.calibrate;
  return model::TrainMotionModel(training, tp);
}

// The DoF the model's classifier takes relative to the motion's first posture.
std::vector<int> ClassifierRelativeDofs(const model::MotionModel& model) {
  return model.info().classifier.relative_dofs;
}

// Where run r (of `runs`) of held-out motion h sits in InterferenceResult::runs.
size_t RunIndex(int h, int r, int runs) {
  return (static_cast<size_t>(h) * static_cast<size_t>(runs)) + static_cast<size_t>(r);
}

occupancy::GridSpec WorldGrid(const occupancy::GridSpec& recording, const planning::Scene& scene) {
  occupancy::GridSpec g = recording;
  g.origin += Eigen::Vector3d(scene.human_frame.x, scene.human_frame.y, scene.human_frame.z);
  return g;
}

// A cost that is only the interference term with weight 1: StateCost(q) is the occupancy summed
// over the robot's interference points.
planning::TrajectoryCost InterferenceOnly(const session::PlanningWorld& world,
                                          std::shared_ptr<const planning::InterferenceField> f) {
  planning::CostParams weights;
  weights.obstacle_weight = 0.0;
  weights.clearance = 0.0;
  weights.smoothness_weight = 0.0;
  weights.length_weight = 0.0;
  weights.interference_weight = 1.0;
  return planning::TrajectoryCost(world.robot, world.sdf, weights, std::move(f));
}

// Interference integral of a path whose columns are dt seconds apart (rectangle rule).
double PathIntegral(const planning::TrajectoryCost& cost,
                    const Eigen::Ref<const Eigen::MatrixXd>& path, double dt) {
  planning::CostWorkspace ws;
  bool collides = false;
  double penetration = 0.0;
  double sum = 0.0;
  for (Eigen::Index t = 0; t < path.cols(); ++t) {
    sum += cost.StateCost(path.col(t), ws, &collides, &penetration);
  }
  return sum * dt;
}

double StateInterference(const planning::TrajectoryCost& cost,
                         const Eigen::Ref<const Eigen::VectorXd>& q) {
  planning::CostWorkspace ws;
  bool collides = false;
  double penetration = 0.0;
  return cost.StateCost(q, ws, &collides, &penetration);
}

// One STOMP plan from start to goal that ignores the person (the replanner's first tick).
struct Plan {
  Eigen::MatrixXd path;  // rows = joints, cols = waypoints
  double dt = 0.0;       // s between columns
};
Plan NaivePlan(const session::PlanningWorld& world, const Eigen::VectorXd& start,
               const Eigen::VectorXd& goal, const planning::ReplannerParams& planner,
               uint64_t seed) {
  planning::ReplannerParams p = planner;
  p.mode = planning::InterferenceMode::kNaive;
  p.seed = seed;
  p.threads = 1;
  const planning::TrajectoryCost cost(world.robot, world.sdf, p.cost, nullptr);
  planning::MultiTaskReplanner replanner(cost, {planning::ReplannerTask{"goal", goal}}, start, p);
  const planning::TickResult tick = replanner.Tick(nullptr, {}, 0.0);
  return Plan{tick.tasks[0].result.trajectory, tick.tasks[0].result.dt};
}

// The final prediction: the posterior after the whole motion, and its occupancy in the world.
struct FinalPrediction {
  std::shared_ptr<const planning::InterferenceField> field;
  int argmax = -1;
};
FinalPrediction PredictAtEnd(const model::MotionModel& model, const motion::Trajectory& t,
                             const planning::Scene& scene, double frame_period) {
  prediction::MotionClassifier classifier(model::ClassifierFromModel(model));
  for (int i = 0; i < t.size(); ++i)
    (void)classifier.Update(SampleTime(t, i, frame_period), t.q.col(i));
  const Eigen::VectorXd posterior = classifier.Posterior();
  std::vector<std::shared_ptr<const occupancy::SweptVolume>> volumes;
  for (const model::ClassModel& c : model.classes()) volumes.push_back(c.swept_volume);
  occupancy::OccupancyPredictor predictor(volumes);
  predictor.Update(posterior);
  FinalPrediction out;
  out.field = std::make_shared<const planning::InterferenceField>(WorldGrid(model.grid(), scene),
                                                                  predictor.values());
  Eigen::Index best = 0;
  posterior.maxCoeff(&best);
  out.argmax = static_cast<int>(best);
  return out;
}

// One session: the motion streamed in time, a tick every tick_duration, for every step (a robot
// that reached its goal keeps replanning from there and holds it while that stays the best).
struct Trace {
  std::vector<planning::TickResult> ticks;
  std::vector<Eigen::VectorXd> posteriors;  // per tick, the posterior its occupancy used
  // rows = joints, cols = samples of the executed motion, sample_dt apart, without the samples
  // where the robot holds at the goal of the tick's winner (waiting there is not motion).
  Eigen::MatrixXd executed;
  double sample_dt = 0.0;  // s per executed sample
  int first_arrival = -1;  // first tick (1-based) that ended at the winner's goal; -1 = none
  int final_task = -1;     // task whose goal the robot is at after the last tick; -1 = none
};
Trace RunSession(std::shared_ptr<const model::MotionModel> model,
                 std::shared_ptr<const session::PlanningWorld> world,
                 const std::vector<planning::ReplannerTask>& tasks, const Eigen::VectorXd& start,
                 planning::InterferenceMode mode, uint64_t seed, const motion::Trajectory& motion,
                 const CommonParams& p, int substeps) {
  session::SessionConfig config;
  config.model = std::move(model);
  config.world = std::move(world);
  config.tasks = tasks;
  config.start = start;
  config.planner = p.planner;
  config.planner.mode = mode;
  config.planner.seed = seed;
  // Sessions run side by side on the experiment's threads; each plans its tasks on its own.
  config.planner.threads = 1;
  session::PlanningSession session(config);
  const double tau = p.planner.tick_duration;
  const double tolerance = p.planner.goal_tolerance;
  Trace trace;
  trace.sample_dt = tau / substeps;
  trace.executed.resize(config.world->robot->dof(), static_cast<Eigen::Index>(p.steps) * substeps);
  Eigen::Index samples = 0;
  int next = 0;
  // What the robot executes: the latest winner's timed trajectory from the tick it won (a tick
  // without one goes on along it), at rest at the start before any.
  planning::TimedTrajectory executing;
  Eigen::VectorXd goal;
  double executing_from = 0.0;  // time into `executing` at this tick's start, s
  Eigen::VectorXd q(config.world->robot->dof());
  for (int i = 0; i < p.steps; ++i) {
    const double now = i * tau;
    while (next < motion.size() && SampleTime(motion, next, p.frame_period) <= now) {
      (void)session.AddPose(SampleTime(motion, next, p.frame_period), motion.q.col(next));
      ++next;
    }
    session::SessionTick tick = session.Tick(now);
    const planning::TickResult& plan = tick.plan;
    if (plan.best_task >= 0) {
      const planning::TaskPlan& best = plan.tasks[static_cast<size_t>(plan.best_task)];
      executing = best.trajectory;
      goal = best.result.trajectory.rightCols<1>();
      executing_from = 0.0;
    } else if (!executing.empty()) {
      executing_from += tau;
    }
    for (int s = 0; s < substeps; ++s) {
      const double at = (s + 0.5) * trace.sample_dt;
      if (executing.empty()) {
        trace.executed.col(samples++) = plan.start;
        continue;
      }
      executing.Sample(executing_from + at, q);
      if (plan.goal_reached && (q - goal).norm() <= tolerance) {
        continue;  // at the goal: arrived, or holding it
      }
      trace.executed.col(samples++) = q;
    }
    if (plan.goal_reached && trace.first_arrival < 0) trace.first_arrival = i + 1;
    trace.ticks.push_back(std::move(tick.plan));
    trace.posteriors.push_back(std::move(tick.posterior));
  }
  trace.executed.conservativeResize(Eigen::NoChange, samples);
  if (!trace.ticks.empty() && trace.ticks.back().goal_reached) {
    trace.final_task = trace.ticks.back().best_task;
  }
  return trace;
}

void MeanSd(const std::vector<double>& v, double* mean, double* sd, double* lo, double* hi) {
  FORESIGHT_DEMAND(!v.empty());
  *mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  double ss = 0.0;
  for (const double x : v) ss += (x - *mean) * (x - *mean);
  *sd = v.size() > 1 ? std::sqrt(ss / static_cast<double>(v.size() - 1)) : 0.0;
  *lo = *std::min_element(v.begin(), v.end());
  *hi = *std::max_element(v.begin(), v.end());
}

void CheckLibrary(const motion::MotionLibrary& library) {
  if (library.classes.size() < 2) {
    Invalid("the library needs at least 2 classes, got " + std::to_string(library.classes.size()));
  }
  for (const motion::MotionClass& mc : library.classes) {
    for (const motion::Trajectory& t : mc.trajectories) {
      if (t.size() < 2 || t.q.rows() != motion::kHumanDof) {
        Invalid("class '" + mc.name + "': trajectory '" + t.source + "' has " +
                std::to_string(t.size()) + " postures of " + std::to_string(t.q.rows()) +
                " DoF (need >= 2 of " + std::to_string(motion::kHumanDof) + ")");
      }
    }
  }
}

// A class by name, else by 0-based index.
int ClassIndex(const motion::MotionLibrary& library, const std::string& name) {
  std::ostringstream known;
  for (size_t c = 0; c < library.classes.size(); ++c) {
    if (library.classes[c].name == name) return static_cast<int>(c);
    known << (c ? ", " : "") << library.classes[c].name;
  }
  size_t used = 0;
  int index = -1;
  try {
    index = std::stoi(name, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == name.size() && !name.empty() && index >= 0 &&
      index < static_cast<int>(library.classes.size())) {
    return index;
  }
  Invalid("unknown class '" + name + "' (known: " + known.str() + ", or an index 0.." +
          std::to_string(library.classes.size() - 1) + ")");
}

// Mean final hand position of every class, in the world.
std::vector<Eigen::Vector3d> MeanFinalHands(const motion::MotionLibrary& library,
                                            const motion::HumanModel& human,
                                            const planning::Scene& scene) {
  const Eigen::Isometry3d X_WR = scene.human_frame.ToIsometry();
  std::vector<Eigen::Vector3d> hands;
  for (const motion::MotionClass& mc : library.classes) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (const motion::Trajectory& t : mc.trajectories) {
      sum += X_WR * human.HandPosition(t.q.col(t.size() - 1));
    }
    hands.push_back(mc.trajectories.empty()
                        ? Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity())
                        : Eigen::Vector3d(sum / static_cast<double>(mc.trajectories.size())));
  }
  return hands;
}

std::function<void(int)> Stage(const ExperimentProgress& progress, int total,
                               const std::string& what) {
  if (!progress) return nullptr;
  progress(0, total, what);
  return [progress, total, what](int done) { progress(done, total, what); };
}

}  // namespace

model::TrainingParams DefaultTraining() {
  model::TrainingParams p;
  p.gmm.components = 20;
  p.gmm.covariance_floor = 1e-4;
  p.time_scale = 1.0;
  p.threads = 2;
  p.human.hand_radius = 0.15;
  p.classifier.relative_dofs.clear();
  return p;
}

planning::ReplannerParams DefaultPlanner() {
  planning::ReplannerParams p;
  p.stomp.waypoints = 64;
  p.stomp.iterations = 50;
  p.stomp.duration = 3.0;
  p.tick_duration = 0.25;
  return p;
}

namespace {

// Every motion of a library as (class, trajectory), with its swept volume placed in the scene as
// a 0/1 interference field on the grid training would choose.
struct PlacedMotions {
  std::vector<std::pair<int, int>> motions;
  std::vector<std::shared_ptr<const planning::InterferenceField>> fields;
};

PlacedMotions PlaceMotions(const motion::MotionLibrary& library, const motion::HumanModel& human,
                           const planning::Scene& scene, const CommonParams& p,
                           const ExperimentProgress& progress) {
  const occupancy::GridSpec grid =
      p.training.auto_grid ? model::AutomaticGrid(library, human, p.training.grid.voxel_size,
                                                  p.training.auto_grid_margin)
                           : p.training.grid;
  PlacedMotions out;
  for (size_t c = 0; c < library.classes.size(); ++c) {
    for (size_t j = 0; j < library.classes[c].trajectories.size(); ++j) {
      out.motions.emplace_back(static_cast<int>(c), static_cast<int>(j));
    }
  }
  const int num_motions = static_cast<int>(out.motions.size());
  out.fields.resize(out.motions.size());
  ParallelFor(num_motions, p.threads, Stage(progress, num_motions, "motion volumes"), [&](int m) {
    const auto [c, j] = out.motions[m];
    const occupancy::SweptVolume v = occupancy::ComputeSweptVolume(
        human, library.classes[c].trajectories[j].q, grid, p.training.swept);
    Eigen::VectorXf values = Eigen::VectorXf::Zero(grid.size());
    for (const int64_t i : v.indices()) values[static_cast<Eigen::Index>(i)] = 1.f;
    out.fields[m] = std::make_shared<const planning::InterferenceField>(WorldGrid(grid, scene),
                                                                        std::move(values));
  });
  return out;
}

// Candidate goals: the scene's, and one reach_goal_clearance above each class's mean final hand
// position (IK from the start, clear of the static obstacles).
std::vector<planning::ReplannerTask> CandidateGoals(const motion::MotionLibrary& library,
                                                    const session::PlanningWorld& world,
                                                    const motion::HumanModel& human,
                                                    const InterferenceParams& params) {
  const planning::Scene& scene = world.scene;
  const CommonParams& p = params.common;
  std::vector<planning::ReplannerTask> candidates;
  for (const planning::TaskGoal& goal : scene.goals)
    candidates.push_back({goal.name, goal.configuration});
  if (params.reach_goal_clearance >= 0.0) {
    const planning::TrajectoryCost static_cost(world.robot, world.sdf, p.planner.cost, nullptr);
    const auto obstacle_free = [&](const Eigen::VectorXd& q) {
      planning::CostWorkspace ws;
      bool collides = false;
      return static_cost.StateCost(q, ws, &collides, nullptr) == 0.0 && !collides;
    };
    const std::vector<Eigen::Vector3d> hands = MeanFinalHands(library, human, scene);
    for (size_t c = 0; c < hands.size(); ++c) {
      planning::IkTarget target;
      target.p_W =
          hands[c] +
          Eigen::Vector3d(0.0, 0.0, p.training.human.hand_radius + params.reach_goal_clearance);
      planning::IkParams ik;
      ik.seed = p.seed;
      const planning::IkResult solved =
          planning::SolveIk(*world.robot, target, scene.start, ik, obstacle_free);
      if (solved.success) candidates.push_back({"above_" + library.classes[c].name, solved.q});
    }
  }
  if (candidates.empty())
    Invalid("scene '" + scene.name + "' has no goals and no reach goal was found");
  return candidates;
}

// The index of the candidate named `name`; throws std::invalid_argument listing the known ones.
int NamedGoal(const std::vector<planning::ReplannerTask>& candidates, const std::string& name) {
  std::ostringstream known;
  for (size_t g = 0; g < candidates.size(); ++g) {
    if (candidates[g].name == name) return static_cast<int>(g);
    known << (g ? ", " : "") << candidates[g].name;
  }
  Invalid("unknown goal '" + name + "' (known: " + known.str() + ")");
}

// Conflict (rows = candidates, cols = motions) of each candidate's naive path with each motion:
// its interference integral, or < 0 where the motion is not eligible for it. The model predicts
// a class's volume, not the motion's own, so a motion is eligible only when the start and goal
// are clear of every motion of its class.
Eigen::MatrixXd ConflictMatrix(const session::PlanningWorld& world,
                               const std::vector<planning::ReplannerTask>& candidates,
                               const PlacedMotions& placed, const CommonParams& p,
                               const ExperimentProgress& progress) {
  const planning::Scene& scene = world.scene;
  const int num_goals = static_cast<int>(candidates.size());
  const int num_motions = static_cast<int>(placed.motions.size());
  std::vector<Plan> paths(static_cast<size_t>(num_goals));
  ParallelFor(num_goals, p.threads, Stage(progress, num_goals, "naive paths"), [&](int g) {
    paths[g] = NaivePlan(world, scene.start, candidates[g].goal, p.planner, p.seed);
  });
  Eigen::MatrixXd conflict = Eigen::MatrixXd::Zero(num_goals, num_motions);
  ParallelFor(num_motions, p.threads, Stage(progress, num_motions, "conflicts"), [&](int m) {
    const planning::TrajectoryCost cost = InterferenceOnly(world, placed.fields[m]);
    const bool start_clear = StateInterference(cost, scene.start) == 0.0;
    for (int g = 0; g < num_goals; ++g) {
      const bool clear = start_clear && StateInterference(cost, candidates[g].goal) == 0.0;
      conflict(g, m) = clear ? PathIntegral(cost, paths[g].path, paths[g].dt) : -1.0;
    }
  });
  for (int g = 0; g < num_goals; ++g) {
    for (int m = 0; m < num_motions; ++m) {
      if (conflict(g, m) >= 0.0) continue;
      for (int o = 0; o < num_motions; ++o) {
        if (placed.motions[o].first == placed.motions[m].first) {
          conflict(g, o) = std::min(conflict(g, o), -1.0);
        }
      }
    }
  }
  return conflict;
}

// The goal whose `held_out` most conflicting eligible motions conflict the most in sum (ties:
// candidate order; 0 when none has enough, which PickHeldOut reports).
int MostConflictingGoal(const Eigen::MatrixXd& conflict, int held_out) {
  const auto top_sum = [&](int g) {
    std::vector<double> v;
    for (Eigen::Index m = 0; m < conflict.cols(); ++m) {
      if (conflict(g, m) > 0.0) v.push_back(conflict(g, m));
    }
    if (static_cast<int>(v.size()) < held_out) return -1.0;
    std::sort(v.begin(), v.end(), std::greater<double>());
    return std::accumulate(v.begin(), v.begin() + held_out, 0.0);
  };
  int goal = -1;
  double best = -1.0;
  for (int g = 0; g < static_cast<int>(conflict.rows()); ++g) {
    const double score = top_sum(g);
    if (score > best) {
      best = score;
      goal = g;
    }
  }
  return goal < 0 ? 0 : goal;
}

// The held-out motions (indices into placed.motions) for the goal of `result`, whose conflicts
// are `row`: as many classes as conflict, round after round the most conflicting motion left of
// each class, in order of conflict (ties: library order). Fills result->eligible and
// ->conflicting; throws std::invalid_argument when fewer than held_out motions conflict.
std::vector<int> PickHeldOut(const Eigen::VectorXd& row, const PlacedMotions& placed, int held_out,
                             InterferenceResult* result) {
  const int num_motions = static_cast<int>(placed.motions.size());
  std::vector<int> order;
  for (int m = 0; m < num_motions; ++m) {
    if (row(m) >= 0.0) ++result->eligible;
    if (row(m) > 0.0) order.push_back(m);
  }
  result->conflicting = static_cast<int>(order.size());
  if (result->conflicting < held_out) {
    std::ostringstream msg;
    msg << "scene '" << result->scene << "', goal '" << result->goal << "': only "
        << result->conflicting << " of " << num_motions
        << " motions cross the robot's path with its start and goal clear, " << held_out
        << " are needed (another scene or goal, or fewer held-out motions)";
    Invalid(msg.str());
  }
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return row(a) > row(b); });
  std::vector<int> picked;
  std::vector<uint8_t> used(order.size(), 0);
  while (static_cast<int>(picked.size()) < held_out) {
    std::vector<int> round_classes;
    for (size_t i = 0; i < order.size() && static_cast<int>(picked.size()) < held_out; ++i) {
      const int c = placed.motions[order[i]].first;
      if (used[i] ||
          std::find(round_classes.begin(), round_classes.end(), c) != round_classes.end()) {
        continue;
      }
      used[i] = 1;
      round_classes.push_back(c);
      picked.push_back(order[i]);
    }
  }
  return picked;
}

// Runs every held-out motion's sessions, `runs` planner seeds in naive and predicted mode, into
// result->runs, each scored against that motion's final prediction.
void RunInterferenceSessions(const motion::MotionLibrary& library,
                             const std::shared_ptr<const model::MotionModel>& model,
                             const std::shared_ptr<const session::PlanningWorld>& world,
                             const planning::ReplannerTask& task,
                             const std::vector<std::pair<int, int>>& held,
                             const std::vector<FinalPrediction>& finals,
                             const InterferenceParams& params, const ExperimentProgress& progress,
                             InterferenceResult* result) {
  const CommonParams& p = params.common;
  const planning::Scene& scene = world->scene;
  const std::vector<planning::ReplannerTask> tasks = {task};
  const int num_held = static_cast<int>(held.size());
  result->runs.resize(static_cast<size_t>(num_held) * static_cast<size_t>(params.runs));
  for (int h = 0; h < num_held; ++h) {
    for (int r = 0; r < params.runs; ++r) {
      InterferenceRun& run = result->runs[RunIndex(h, r, params.runs)];
      run.trajectory = h;
      run.run = r;
      run.seed = Mix(p.seed, static_cast<uint64_t>(r));
    }
  }
  const int jobs = num_held * params.runs * 2;
  ParallelFor(jobs, p.threads, Stage(progress, jobs, "sessions"), [&](int job) {
    const int h = job / (2 * params.runs);
    const int r = (job / 2) % params.runs;
    const bool predicted = job % 2 == 1;
    const motion::Trajectory& t = library.classes[held[h].first].trajectories[held[h].second];
    InterferenceRun& run = result->runs[RunIndex(h, r, params.runs)];
    const Trace trace = RunSession(
        model, world, tasks, scene.start,
        predicted ? planning::InterferenceMode::kPredicted : planning::InterferenceMode::kNaive,
        run.seed, t, p, params.substeps);
    const double cost =
        PathIntegral(InterferenceOnly(*world, finals[h].field), trace.executed, trace.sample_dt);
    // The two modes of a run write different fields of it.
    (predicted ? run.predicted_cost : run.naive_cost) = cost;
    (predicted ? run.predicted_reached : run.naive_reached) = trace.final_task == 0;
    (predicted ? run.predicted_distance : run.naive_distance) =
        (trace.ticks.back().executed_to -
         world->robot->UnwrapNear(tasks[0].goal, trace.ticks.back().executed_to))
            .norm();
    (predicted ? run.predicted_arrival : run.naive_arrival) = trace.first_arrival;
  });
}

// One row per held-out motion (its runs' costs summarised) and the experiment's means.
void SummariseInterference(const motion::MotionLibrary& library,
                           const std::vector<std::pair<int, int>>& held,
                           const std::vector<double>& conflicts,
                           const std::vector<FinalPrediction>& finals, int runs,
                           InterferenceResult* result) {
  const int num_held = static_cast<int>(held.size());
  result->all_reached = true;
  double ratio_sum = 0.0;
  for (int h = 0; h < num_held; ++h) {
    InterferenceTrajectory row;
    row.name = MotionName(library, held[h].first, held[h].second);
    row.class_index = held[h].first;
    row.conflict = conflicts[h];
    row.class_name = library.classes[held[h].first].name;
    row.final_class = finals[h].argmax;
    row.final_class_name = library.classes[finals[h].argmax].name;
    std::vector<double> naive, predicted;
    row.reached_goal = true;
    for (int r = 0; r < runs; ++r) {
      const InterferenceRun& run = result->runs[RunIndex(h, r, runs)];
      naive.push_back(run.naive_cost);
      predicted.push_back(run.predicted_cost);
      row.reached_goal = row.reached_goal && run.naive_reached && run.predicted_reached;
      result->mean_naive += run.naive_cost;
      result->mean_predicted += run.predicted_cost;
    }
    MeanSd(naive, &row.naive_mean, &row.naive_sd, &row.naive_min, &row.naive_max);
    MeanSd(predicted, &row.predicted_mean, &row.predicted_sd, &row.predicted_min,
           &row.predicted_max);
    row.ratio = row.naive_mean > 0.0 ? row.predicted_mean / row.naive_mean : 0.0;
    ratio_sum += row.ratio;
    result->all_reached = result->all_reached && row.reached_goal;
    result->trajectories.push_back(std::move(row));
  }
  result->mean_naive /= static_cast<double>(result->runs.size());
  result->mean_predicted /= static_cast<double>(result->runs.size());
  result->mean_ratio = ratio_sum / num_held;
}

}  // namespace

InterferenceResult RunInterference(const motion::MotionLibrary& library,
                                   const std::shared_ptr<const session::PlanningWorld>& world,
                                   const InterferenceParams& params,
                                   const ExperimentProgress& progress) {
  const Clock::time_point started = Clock::now();
  if (!world || !world->robot || !world->sdf) Invalid("interference: a planning world is required");
  const planning::Scene& scene = world->scene;
  const CommonParams& p = params.common;
  CheckCommon(p, scene);
  if (params.runs < 1) Invalid("runs must be >= 1, got " + std::to_string(params.runs));
  if (params.substeps < 1) Invalid("substeps must be >= 1, got " + std::to_string(params.substeps));
  CheckLibrary(library);

  const motion::HumanModel human(p.training.human);
  const PlacedMotions placed = PlaceMotions(library, human, scene, p, progress);
  const std::vector<planning::ReplannerTask> candidates =
      CandidateGoals(library, *world, human, params);
  const int named_goal = params.goal.empty() ? -1 : NamedGoal(candidates, params.goal);
  const Eigen::MatrixXd conflict = ConflictMatrix(*world, candidates, placed, p, progress);
  const int goal = named_goal >= 0 ? named_goal : MostConflictingGoal(conflict, p.held_out);

  InterferenceResult result;
  result.scene = scene.name;
  result.goal = candidates[goal].name;
  result.goal_configuration = candidates[goal].goal;
  const Eigen::VectorXd row = conflict.row(goal).transpose();
  const std::vector<int> order = PickHeldOut(row, placed, p.held_out, &result);
  std::vector<std::pair<int, int>> held;
  std::vector<double> conflicts;
  for (const int m : order) {
    held.push_back(placed.motions[m]);
    conflicts.push_back(row(m));
  }

  if (progress) progress(0, 1, "training");
  const std::shared_ptr<const model::MotionModel> model = Train(Without(library, held), p);
  result.relative_dofs = ClassifierRelativeDofs(*model);
  if (progress) progress(1, 1, "training");

  std::vector<FinalPrediction> finals;
  finals.reserve(held.size());
  for (const auto& [c, j] : held) {
    finals.push_back(
        PredictAtEnd(*model, library.classes[c].trajectories[j], scene, p.frame_period));
  }
  RunInterferenceSessions(library, model, world, candidates[goal], held, finals, params, progress,
                          &result);
  SummariseInterference(library, held, conflicts, finals, params.runs, &result);
  result.seconds = common::SecondsSince(started);
  return result;
}

SwitchResult RunSwitch(const motion::MotionLibrary& library,
                       std::shared_ptr<const session::PlanningWorld> world,
                       const SwitchParams& params, const ExperimentProgress& progress) {
  const Clock::time_point started = Clock::now();
  if (!world || !world->robot || !world->sdf) Invalid("switch: a planning world is required");
  const planning::Scene& scene = world->scene;
  const CommonParams& p = params.common;
  CheckCommon(p, scene);
  if (!(params.approach >= 0.0 && params.approach < 1.0)) {
    Invalid("approach must be in [0, 1), got " + std::to_string(params.approach));
  }
  if (!(params.start_margin >= 0.0 && std::isfinite(params.start_margin))) {
    Invalid("start_margin must be finite and >= 0, got " + std::to_string(params.start_margin) +
            " rad");
  }
  if (!(params.max_cup_distance > 0.0 && std::isfinite(params.max_cup_distance))) {
    Invalid("max_cup_distance must be positive and finite, got " +
            std::to_string(params.max_cup_distance) + " m");
  }
  if (scene.goals.size() < 2) {
    Invalid("scene '" + scene.name + "' needs at least two goals (cups), has " +
            std::to_string(scene.goals.size()));
  }
  CheckLibrary(library);

  const motion::HumanModel human(p.training.human);
  const std::vector<Eigen::Vector3d> hand_W = MeanFinalHands(library, human, scene);
  if (!params.cup_classes.empty() && params.cup_classes.size() != scene.goals.size()) {
    Invalid("cup_classes names " + std::to_string(params.cup_classes.size()) + " classes, scene '" +
            scene.name + "' has " + std::to_string(scene.goals.size()) + " goals");
  }
  SwitchResult result;
  result.scene = scene.name;
  for (size_t g = 0; g < scene.goals.size(); ++g) {
    const planning::TaskGoal& goal = scene.goals[g];
    result.tasks.push_back(goal.name);
    if (!goal.tool_position_W) {
      Invalid("scene '" + scene.name + "': goal '" + goal.name +
              "' has no tool_position (needed to find the class reaching it)");
    }
    CupClass cup;
    cup.goal = goal.name;
    cup.distance = std::numeric_limits<double>::infinity();
    std::ostringstream seen;
    for (size_t c = 0; c < hand_W.size(); ++c) {
      const double d = (hand_W[c] - *goal.tool_position_W).head<2>().norm();
      seen << (c ? ", " : "") << library.classes[c].name << " " << d;
      if (d < cup.distance) {
        cup.distance = d;
        cup.class_index = static_cast<int>(c);
      }
    }
    if (!params.cup_classes.empty()) {
      cup.class_index = ClassIndex(library, params.cup_classes[g]);
      cup.distance = (hand_W[cup.class_index] - *goal.tool_position_W).head<2>().norm();
    } else if (!(cup.distance <= params.max_cup_distance)) {
      std::ostringstream msg;
      msg << "no class reaches goal '" << goal.name << "' of scene '" << scene.name << "' within "
          << params.max_cup_distance
          << " m (horizontal distance of each class's mean final hand position, m: " << seen.str()
          << ")";
      Invalid(msg.str());
    }
    cup.class_name = library.classes[cup.class_index].name;
    for (const CupClass& other : result.cups) {
      if (other.class_index == cup.class_index) {
        Invalid("goals '" + other.goal + "' and '" + cup.goal + "' are both nearest to class '" +
                cup.class_name + "'");
      }
    }
    result.cups.push_back(cup);
  }

  // Held-out motions: evenly spaced through each cup class.
  std::vector<std::pair<int, int>> held;
  std::vector<int> held_cup;
  for (size_t k = 0; k < result.cups.size(); ++k) {
    const int c = result.cups[k].class_index;
    const int n = static_cast<int>(library.classes[c].trajectories.size());
    if (n < p.held_out + 2) {
      Invalid("class '" + result.cups[k].class_name + "' has " + std::to_string(n) +
              " motions; holding out " + std::to_string(p.held_out) +
              " must leave at least 2 for training");
    }
    for (int i = 0; i < p.held_out; ++i) {
      held.emplace_back(c, static_cast<int>((i + 0.5) * n / p.held_out));
      held_cup.push_back(static_cast<int>(k));
    }
  }
  if (progress) progress(0, 1, "training");
  const std::shared_ptr<const model::MotionModel> model = Train(Without(library, held), p);
  result.relative_dofs = ClassifierRelativeDofs(*model);
  if (progress) progress(1, 1, "training");

  // The robot's start for each cup: on its naive path there, at least `approach` of the way
  // and far enough that the cup is the nearer task by start_margin (see the header).
  std::vector<planning::ReplannerTask> tasks;
  for (const planning::TaskGoal& goal : scene.goals)
    tasks.push_back({goal.name, goal.configuration});
  std::vector<Eigen::VectorXd> starts;
  const planning::TrajectoryCost static_cost(world->robot, world->sdf, p.planner.cost, nullptr);
  for (size_t k = 0; k < result.cups.size(); ++k) {
    const Plan plan =
        NaivePlan(*world, scene.start, scene.goals[k].configuration, p.planner, p.seed);
    constexpr int kSamples = 201;
    const Eigen::MatrixXd even = planning::ResampleByArcLength(plan.path, kSamples);
    const auto margin_at = [&](Eigen::Index i) {
      const Eigen::VectorXd q = even.col(i);
      const double own = (world->robot->UnwrapNear(scene.goals[k].configuration, q) - q).norm();
      double other = std::numeric_limits<double>::infinity();
      for (size_t g = 0; g < scene.goals.size(); ++g) {
        if (g == k) continue;
        other =
            std::min(other, (world->robot->UnwrapNear(scene.goals[g].configuration, q) - q).norm());
      }
      return other - own;
    };
    Eigen::Index at = static_cast<Eigen::Index>(std::lround(params.approach * (kSamples - 1)));
    while (at < kSamples - 1 && margin_at(at) < params.start_margin) ++at;
    const Eigen::VectorXd start = even.col(at);
    planning::CostWorkspace ws;
    if (at == kSamples - 1 || !static_cost.IsValid(start, ws)) {
      std::ostringstream msg;
      msg << "no collision-free start on the naive path to goal '" << scene.goals[k].name
          << "' from " << params.approach << " of the way on is nearer to it than to every other"
          << " goal by " << params.start_margin << " rad (best " << margin_at(at) << " rad at "
          << static_cast<double>(at) / (kSamples - 1) << "); lower start_margin or change approach";
      Invalid(msg.str());
    }
    result.cups[k].start_share = static_cast<double>(at) / (kSamples - 1);
    result.cups[k].start_margin = margin_at(at);
    starts.push_back(start);
  }

  // Which classes' volumes hold each goal: the robot's interference points at the goal inside
  // each class's swept volume (a one-class field, occupancy 1 on its voxels).
  const occupancy::GridSpec world_grid = WorldGrid(model->grid(), scene);
  result.goal_occupancy.resize(static_cast<Eigen::Index>(tasks.size()), model->num_classes());
  for (int m = 0; m < model->num_classes(); ++m) {
    const model::ClassModel& c = model->classes()[static_cast<size_t>(m)];
    result.classes.push_back(c.name);
    Eigen::VectorXf values = Eigen::VectorXf::Zero(world_grid.size());
    for (const int64_t index : c.swept_volume->indices()) {
      values[static_cast<Eigen::Index>(index)] = 1.f;
    }
    const planning::TrajectoryCost one_class = InterferenceOnly(
        *world, std::make_shared<const planning::InterferenceField>(world_grid, std::move(values)));
    for (size_t k = 0; k < tasks.size(); ++k) {
      result.goal_occupancy(static_cast<Eigen::Index>(k), m) =
          StateInterference(one_class, tasks[k].goal);
    }
  }

  const int num_held = static_cast<int>(held.size());
  result.runs.resize(2 * static_cast<size_t>(num_held));
  const int jobs = 2 * num_held;
  ParallelFor(jobs, p.threads, Stage(progress, jobs, "sessions"), [&](int job) {
    const int h = job / 2;
    const planning::InterferenceMode mode = job % 2 == 0 ? planning::InterferenceMode::kCurrent
                                                         : planning::InterferenceMode::kPredicted;
    const motion::Trajectory& t = library.classes[held[h].first].trajectories[held[h].second];
    const int cup = held_cup[h];
    const Trace trace = RunSession(model, world, tasks, starts[cup], mode,
                                   Mix(p.seed, static_cast<uint64_t>(h)), t, p, 1);
    SwitchRun& run = result.runs[static_cast<size_t>(job)];
    run.trajectory = MotionName(library, held[h].first, held[h].second);
    run.cup = cup;
    run.mode = mode;
    const int num_tasks = static_cast<int>(tasks.size());
    run.costs.resize(num_tasks, p.steps);
    run.interference.resize(num_tasks, p.steps);
    run.posteriors.resize(model->num_classes(), p.steps);
    for (int i = 0; i < p.steps; ++i) {
      const planning::TickResult& tick = trace.ticks[static_cast<size_t>(i)];
      for (int k = 0; k < num_tasks; ++k) {
        run.costs(k, i) = tick.tasks[k].breakdown.total;
        run.interference(k, i) = tick.tasks[k].breakdown.interference;
      }
      run.posteriors.col(i) = trace.posteriors[static_cast<size_t>(i)];
      run.winners.push_back(tick.best_task);
    }
    run.arrived_task = trace.final_task;
    run.arrival_step = trace.first_arrival;
    run.first_task = run.winners.front();
    run.switch_step = -1;
    for (int i = p.steps - 1; i >= 0; --i) {
      if (run.winners[i] < 0 || run.winners[i] == cup) break;
      run.switch_step = i + 1;
    }
  });
  result.seconds = common::SecondsSince(started);
  return result;
}

}  // namespace foresight::experiment
