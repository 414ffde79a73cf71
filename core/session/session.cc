#include "core/session/session.h"

#include <chrono>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "core/common/clock.h"
#include "core/model/recognizer.h"
#include "core/motion/library.h"
#include "core/motion/trajectory.h"
#include "core/planning/trajectory_cost.h"

namespace foresight::session {
namespace {

using Clock = common::SteadyClock;
using common::SecondsSince;

[[noreturn]] void Invalid(const std::string& what) { throw std::invalid_argument(what); }

void CheckTime(double time_s, const char* what) {
  if (std::isfinite(time_s) && std::abs(time_s) > kMaxSessionTime) {
    std::ostringstream msg;
    msg << what << " time " << time_s << " s is beyond +-" << kMaxSessionTime << " s";
    Invalid(msg.str());
  }
}

// The human frame must be a pure translation for the axis-aligned model grid to stay
// axis-aligned in the world.
constexpr double kMaxHumanFrameYaw = 1e-9;

SessionConfig Checked(SessionConfig config) {
  if (!config.model) Invalid("session config: model is required");
  if (!config.world || !config.world->robot || !config.world->sdf) {
    Invalid("session config: world (scene, robot and distance field) is required");
  }
  if (std::abs(config.world->scene.human_frame.yaw) > kMaxHumanFrameYaw) {
    std::ostringstream msg;
    msg << "scene '" << config.world->scene.name << "': human_frame yaw "
        << config.world->scene.human_frame.yaw
        << " rad is not supported (the model's voxel grid is axis-aligned; rotate the recording "
           "frame offline instead)";
    Invalid(msg.str());
  }
  return config;
}

std::vector<planning::ReplannerTask> ResolveTasks(const SessionConfig& config) {
  const planning::Scene& scene = config.world->scene;
  std::vector<planning::ReplannerTask> tasks;
  if (config.tasks.empty()) {
    if (scene.goals.empty())
      Invalid("scene '" + scene.name + "' has no goals and no task was given");
    for (const planning::TaskGoal& goal : scene.goals) {
      tasks.push_back(planning::ReplannerTask{goal.name, goal.configuration});
    }
    return tasks;
  }
  for (size_t k = 0; k < config.tasks.size(); ++k) {
    planning::ReplannerTask task = config.tasks[k];
    if (task.goal.size() == 0) {
      // An empty goal names a scene goal.
      try {
        task.goal = scene.goals.at(static_cast<size_t>(scene.GoalIndex(task.name))).configuration;
      } catch (const std::invalid_argument& e) {
        Invalid("tasks[" + std::to_string(k) + "]: " + e.what());
      }
    }
    tasks.push_back(std::move(task));
  }
  return tasks;
}

std::vector<std::shared_ptr<const occupancy::SweptVolume>> ClassVolumes(
    const model::MotionModel& model) {
  std::vector<std::shared_ptr<const occupancy::SweptVolume>> volumes;
  for (const model::ClassModel& c : model.classes()) volumes.push_back(c.swept_volume);
  return volumes;
}

}  // namespace

std::shared_ptr<const PlanningWorld> BuildPlanningWorld(planning::Scene scene,
                                                        const std::atomic<bool>* cancel) {
  auto world = std::make_shared<PlanningWorld>();
  world->robot = std::make_shared<const planning::RobotModel>(planning::MakeRobotModel(scene));
  world->sdf = std::make_shared<const planning::SignedDistanceField>(
      planning::BuildSceneDistanceField(scene, *world->robot, cancel));
  world->scene = std::move(scene);
  return world;
}

PlanningSession::PlanningSession(SessionConfig config)
    : config_(Checked(std::move(config))),
      tasks_(ResolveTasks(config_)),
      classifier_(model::ClassifierFromModel(*config_.model)),
      predictor_(std::make_unique<occupancy::OccupancyPredictor>(ClassVolumes(*config_.model))) {
  const planning::Scene& scene = config_.world->scene;
  const Eigen::VectorXd start = config_.start.size() == 0 ? scene.start : config_.start;
  const planning::TrajectoryCost cost(config_.world->robot, config_.world->sdf,
                                      config_.planner.cost, nullptr);
  replanner_ = std::make_unique<planning::MultiTaskReplanner>(cost, tasks_, start, config_.planner,
                                                              config_.task_runner);
  if (config_.start_velocity.size() != 0)
    replanner_->SetConfiguration(start, config_.start_velocity);
  world_grid_ = config_.model->grid();
  world_grid_.origin +=
      Eigen::Vector3d(scene.human_frame.x, scene.human_frame.y, scene.human_frame.z);
}

void PlanningSession::CheckPoseTime(double time_s) const {
  if (last_pose_.size() > 0 && time_s < last_pose_time_) {
    std::ostringstream msg;
    msg.precision(15);
    msg << "pose time " << time_s << " s is before the previous pose's " << last_pose_time_ << " s";
    Invalid(msg.str());
  }
}

bool PlanningSession::AddPose(double time_s, const Eigen::Ref<const Eigen::VectorXd>& q) {
  const Clock::time_point start = Clock::now();
  CheckTime(time_s, "pose");
  CheckPoseTime(time_s);
  if (q.size() == motion::kHumanDof && q.allFinite()) {
    // One value far outside the human model's range would overflow every class's score.
    const std::string implausible = motion::ImplausibleReason(q);
    if (!implausible.empty()) Invalid("pose: " + implausible);
  }
  // The classifier validates size and finiteness too and leaves its state unchanged when it
  // throws; the unwrapper takes the pose as its reference only once the classifier did.
  const Eigen::VectorXd& unwrapped = unwrapper_.Unwrap(q);
  const bool fresh = classifier_.Update(time_s, unwrapped);
  unwrapper_.Accept();
  last_pose_ = unwrapped;
  last_pose_time_ = time_s;
  pending_prediction_seconds_ += SecondsSince(start);
  return fresh;
}

void PlanningSession::ReportRobotState(const Eigen::Ref<const Eigen::VectorXd>& configuration,
                                       const Eigen::Ref<const Eigen::VectorXd>& velocity) {
  if (config_.execution != Execution::kReported) {
    Invalid(
        "robot state reports need the reported execution mode (the session simulates the "
        "robot)");
  }
  const std::string why = config_.world->robot->DescribeLimitViolation(configuration);
  if (!why.empty()) Invalid("robot state outside the joint limits: " + why);
  replanner_->SetConfiguration(configuration, velocity);
}

SessionTick PlanningSession::Tick(std::optional<double> time_s,
                                  const planning::Termination& termination) {
  double time = 0.0;
  if (time_s) {
    if (!std::isfinite(*time_s)) Invalid("tick time must be finite");
    CheckTime(*time_s, "tick");
    if (last_tick_time_ && *time_s < *last_tick_time_) {
      std::ostringstream msg;
      msg << "tick time " << *time_s << " s is before the previous tick's " << *last_tick_time_
          << " s";
      Invalid(msg.str());
    }
    time = *time_s;
  } else if (last_tick_time_) {
    time = *last_tick_time_ + config_.planner.tick_duration;
  } else {
    time = last_pose_.size() > 0 ? last_pose_time_ : 0.0;
  }
  // Simulated execution covers the time since the previous tick (a nominal tick for the first).
  std::optional<double> execute;
  if (config_.execution == Execution::kReported) {
    execute = 0.0;
  } else if (last_tick_time_) {
    execute = time - *last_tick_time_;
  }

  SessionTick out;
  out.time = time;
  out.poses = classifier_.postures();
  out.prediction_seconds = pending_prediction_seconds_;

  const Clock::time_point occupancy_start = Clock::now();
  out.posterior = classifier_.Posterior();
  if (classifier_.postures() > 0) {
    predictor_->Update(out.posterior);
  } else if (predictor_->version() == 0) {
    predictor_->Clear();
  }
  out.occupancy_version = predictor_->version();
  std::shared_ptr<const planning::InterferenceField> field;
  switch (config_.planner.mode) {
    case planning::InterferenceMode::kNaive:
      break;
    case planning::InterferenceMode::kPredicted:
      field =
          std::make_shared<const planning::InterferenceField>(world_grid_, predictor_->values());
      break;
    case planning::InterferenceMode::kCurrent: {
      Eigen::VectorXf values = Eigen::VectorXf::Zero(world_grid_.size());
      if (last_pose_.size() > 0) {
        const occupancy::SweptVolume body =
            occupancy::CurrentOccupancy(config_.model->human_model(), last_pose_,
                                        config_.model->grid(), config_.current_occupancy);
        for (const int64_t index : body.indices()) values[static_cast<Eigen::Index>(index)] = 1.f;
      }
      field = std::make_shared<const planning::InterferenceField>(world_grid_, std::move(values));
      break;
    }
  }
  out.occupancy_seconds = SecondsSince(occupancy_start);

  const Clock::time_point planning_start = Clock::now();
  out.plan = replanner_->Tick(std::move(field), termination, execute);
  out.planning_seconds = SecondsSince(planning_start);
  out.tick = replanner_->tick();
  last_tick_time_ = time;
  pending_prediction_seconds_ = 0.0;
  return out;
}

}  // namespace foresight::session
