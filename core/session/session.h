#pragma once

#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/model/motion_model.h"
#include "core/motion/trajectory.h"
#include "core/occupancy/occupancy_predictor.h"
#include "core/occupancy/swept_volume.h"
#include "core/planning/interference_field.h"
#include "core/planning/replanner.h"
#include "core/planning/robot_model.h"
#include "core/planning/scene.h"
#include "core/planning/signed_distance_field.h"
#include "core/prediction/classifier.h"

namespace foresight::session {

// A scene ready to plan in: the scene, its robot and its precomputed signed distance field.
// Immutable and expensive to build (the distance field): build it once per scene and share it
// between sessions.
struct PlanningWorld {
  planning::Scene scene;
  std::shared_ptr<const planning::RobotModel> robot;
  std::shared_ptr<const planning::SignedDistanceField> sdf;
};

// Builds the robot and the distance field of `scene`. Throws std::invalid_argument when the scene
// cannot be planned in (as MakeRobotModel / BuildSceneDistanceField do), and
// foresight::Cancelled when `cancel` (may be null) reads true during the build.
[[nodiscard]] std::shared_ptr<const PlanningWorld> BuildPlanningWorld(
    planning::Scene scene, const std::atomic<bool>* cancel = nullptr);

// Largest |time| a session accepts for a pose, a tick or a robot state, s (about 317 years):
// Unix times fit, and differences of such times stay exact to microseconds.
inline constexpr double kMaxSessionTime = 1e10;

// Who moves the robot between ticks.
enum class Execution {
  kSimulated,  // the session executes the winning trajectory for the tick's duration
  kReported,   // the client reports the robot's configuration (ReportRobotState)
};

// Everything a session is started with.
struct SessionConfig {
  std::shared_ptr<const model::MotionModel> model;  // required
  std::shared_ptr<const PlanningWorld> world;       // required
  // Tasks to choose between; empty = every goal of the scene, in scene order.
  std::vector<planning::ReplannerTask> tasks;
  // Robot start configuration, one value per robot joint; empty = the scene's start.
  Eigen::VectorXd start;
  // The robot's velocity then, rad/s or m/s per joint; empty = at rest. A resumed session
  // continues a robot in motion: its first plan starts with this velocity.
  Eigen::VectorXd start_velocity;
  // Planner settings. planner.mode chooses what the interference term sees: nothing (naive),
  // the person's current body voxels, or the predicted occupancy. planner.tick_duration is the
  // nominal execution per tick, s.
  planning::ReplannerParams planner;
  Execution execution = Execution::kSimulated;
  // How the person's current body is voxelised for InterferenceMode::kCurrent.
  occupancy::CurrentOccupancyParams current_occupancy;
  // Where a tick's K STOMPs run; empty = planner.threads threads of the session's own.
  planning::BatchRunner task_runner;
};

// What one session tick computed.
struct SessionTick {
  int tick = 0;               // 1 for the first tick
  double time = 0.0;          // session-clock time the tick planned from, s
  int poses = 0;              // human poses accepted so far
  Eigen::VectorXd posterior;  // p(class | poses so far), model class order, sums to 1
  // Version of occupancy() after this tick's update (OccupancyPredictor::version()).
  uint64_t occupancy_version = 0;
  planning::TickResult plan;        // every task's plan, the winner, the executed configuration
  double prediction_seconds = 0.0;  // wall time of the classifier updates since the last tick
  double occupancy_seconds = 0.0;   // wall time of the occupancy refresh and field build
  double planning_seconds = 0.0;    // wall time of the K STOMPs
};

// One person and one robot: the online loop of the paper. Poses feed the class posterior as they
// arrive (AddPose); every Tick refreshes the predicted occupancy from the posterior, hands the
// field the planner's mode asks for to the multi-task replanner, which plans every task from the
// robot's configuration and executes (or, in kReported mode, waits for) the winner.
// Deterministic for the same config and the same calls. Not thread-safe: one thread at a time
// (the replanner itself plans the K tasks in parallel).
class PlanningSession {
 public:
  // Throws std::invalid_argument naming the offending field for a missing model or world, tasks
  // or a start the replanner rejects, an unknown scene goal, or a human frame the model's grid
  // cannot be placed in.
  explicit PlanningSession(SessionConfig config);

  // One observed human posture (kHumanDof values, m / rad, recording frame) at time_s (session
  // clock, s). Its angles are unwrapped against the previous accepted pose (AngleUnwrapper), so
  // a recording that wraps at +-pi gives the same ticks as the same recording unwrapped. Throws
  // std::invalid_argument, leaving the session unchanged, for a wrong size, non-finite values,
  // values outside the human model's range (motion::ImplausibleReason, checked before
  // unwrapping), a time beyond +-kMaxSessionTime or a time before the previous pose's. Returns
  // false for an exact repeat of the previous posture (ignored by the classifier).
  bool AddPose(double time_s, const Eigen::Ref<const Eigen::VectorXd>& q);
  // Throws std::invalid_argument, as AddPose would, when time_s (s) is before the previous
  // accepted pose's; lets a caller refuse a pose before any costly work on it.
  void CheckPoseTime(double time_s) const;

  // kReported mode: the robot's measured configuration (one value per joint), where the next tick
  // plans from. Throws std::invalid_argument (state unchanged) for a wrong size, non-finite values
  // or a configuration outside the joint limits, and in kSimulated mode. `velocity`: the robot's
  // joint velocities (empty = at rest), where the next plan starts from.
  void ReportRobotState(const Eigen::Ref<const Eigen::VectorXd>& configuration,
                        const Eigen::Ref<const Eigen::VectorXd>& velocity = Eigen::VectorXd());

  // Computes one tick at session-clock `time_s` (unset: the previous tick's time plus
  // tick_duration; the first tick: the latest pose's time, or 0). In kSimulated mode the robot
  // executes the winner for the time since the previous tick (tick_duration for the first).
  // Throws std::invalid_argument for a time beyond +-kMaxSessionTime or before the previous
  // tick's.
  [[nodiscard]] SessionTick Tick(std::optional<double> time_s = std::nullopt,
                                 const planning::Termination& termination = {});

  [[nodiscard]] const SessionConfig& config() const { return config_; }
  [[nodiscard]] const model::MotionModel& model() const { return *config_.model; }
  // The tasks in force (scene goals filled in).
  [[nodiscard]] const std::vector<planning::ReplannerTask>& tasks() const { return tasks_; }
  // Predicted occupancy p(x | poses) on the model's grid (recording frame), as of the last tick.
  [[nodiscard]] const occupancy::OccupancyPredictor& occupancy() const { return *predictor_; }
  // The model's grid placed in the world frame (the frame of the planner's interference field).
  [[nodiscard]] const occupancy::GridSpec& world_grid() const { return world_grid_; }
  // Current posterior (uniform before any pose).
  [[nodiscard]] Eigen::VectorXd posterior() const { return classifier_.Posterior(); }
  [[nodiscard]] int poses() const { return classifier_.postures(); }
  // Ticks computed so far.
  [[nodiscard]] int ticks() const { return replanner_->tick(); }
  // The robot's configuration now (where the next tick plans from).
  [[nodiscard]] const Eigen::VectorXd& configuration() const { return replanner_->configuration(); }
  // The latest accepted pose, unwrapped (empty before any).
  [[nodiscard]] const Eigen::VectorXd& last_pose() const { return last_pose_; }

 private:
  SessionConfig config_;
  std::vector<planning::ReplannerTask> tasks_;
  prediction::MotionClassifier classifier_;
  std::unique_ptr<occupancy::OccupancyPredictor> predictor_;
  std::unique_ptr<planning::MultiTaskReplanner> replanner_;
  occupancy::GridSpec world_grid_;
  motion::AngleUnwrapper unwrapper_;
  Eigen::VectorXd last_pose_;
  double last_pose_time_ = 0.0;
  std::optional<double> last_tick_time_;
  double pending_prediction_seconds_ = 0.0;
};

}  // namespace foresight::session
