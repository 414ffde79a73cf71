#pragma once

#include <grpcpp/support/status.h>

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/planning/replanner.h"
#include "core/planning/stomp.h"
#include "core/planning/trajectory_cost.h"
#include "core/session/session.h"
#include "foresight/v1/planning_service.pb.h"
#include "server/keypoint_pose.h"
#include "server/occupancy_stream.h"

namespace foresight::server {

// The planner of a session: core's parameters, their defaults those of core's structs, with the
// fields PlannerParameters sets overridden, and the planning budget of one tick.
struct PlannerSettings {
  // waypoints, iterations, rollouts, duration (PlannerParameters.trajectory_duration).
  planning::StompParams stomp;
  // The weights (occupancy_weight is interference_weight), the obstacle margin (clearance) and
  // the collision check step (max_sphere_step).
  planning::CostParams cost;
  // velocity_scale and acceleration_scale of every trajectory's timing.
  planning::TimingParams timing;
  double time_limit = 0.0;  // planning budget of one tick, s, (0, server cap <= 60]; set by parsing
};

// The replanning period of a session when the client sets none, s: ten plans a second.
inline constexpr double kDefaultTickPeriod = 0.1;

// A validated SessionStart with every default filled in.
struct SessionSettings {
  std::string model_id;
  std::string scene_id;  // exactly one of scene_id and scene_json is set
  std::string scene_json;
  std::vector<planning::ReplannerTask> tasks;  // empty goal = the scene's goal of that name
  Eigen::VectorXd start_state;                 // empty = the scene's start, rad
  Eigen::VectorXd start_velocity;              // empty = at rest; else one per start_state value
  std::vector<std::string> start_joint_names;  // as sent (empty or the robot's, checked at start)
  PlannerSettings planner;
  v1::TickMode tick_mode = v1::TICK_MODE_TIMED;
  double tick_period = kDefaultTickPeriod;  // s, (0, 10]
  uint64_t seed = 0;
  OccupancyStreamParams occupancy;
  session::Execution execution = session::Execution::kSimulated;
  std::string label;  // <= 128 bytes
  KeypointSettings keypoints;
};

// Default planning budget of a TICK_MODE_TIMED tick, as a share of the tick period, in (0, 1]:
// the rest of the period is left for the prediction, the occupancy and the delivery, so that a
// tick that spends its whole budget still ends before the next one is due.
inline constexpr double kTimedDefaultBudgetShare = 0.75;

// Default planning budget of a TICK_MODE_CLIENT tick, s: generous, because a tick cut short by
// its deadline depends on the machine's speed and would break deterministic replay.
inline constexpr double kClientModeDefaultTimeLimit = 10.0;

// The server's default cap on one tick's planning budget (foresight-server --max-tick-time), s.
inline constexpr double kDefaultMaxTickTime = 10.0;

// The server's default cap on one tick's planning work (foresight-server --max-tick-work), in
// STOMP waypoint evaluations: iterations x rollouts x waypoints x tasks. At about 1 us per
// evaluation on a 2020s core (foresight bench tick), a tick at the cap plans in about 50 ms,
// half the 10 Hz period.
inline constexpr double kDefaultMaxTickWork = 50000.0;

// One tick's planning work at `planner`'s settings for `tasks` tasks (see kDefaultMaxTickWork).
[[nodiscard]] double TickWork(const PlannerSettings& planner, int tasks);

// INVALID_ARGUMENT naming start.planner when TickWork(settings.planner, tasks) exceeds
// `max_tick_work`, saying which settings to lower; OK otherwise. ParseSessionStart applies it to
// the tasks a start lists; a session whose tasks come from its scene checks it once the scene is
// known.
[[nodiscard]] grpc::Status CheckTickWork(const SessionSettings& settings, int tasks,
                                         double max_tick_work);

// Validates `start` (every field, against the ranges of planning_service.proto) and fills in the
// defaults. INVALID_ARGUMENT with a google.rpc.BadRequest violation per offending field
// ("start.planner.waypoints", "start.tasks[1].goal_positions[3]", ...); OK otherwise. Scene and
// model existence are not checked here (the caller looks them up).
// max_tick_time (s, > 0) is the server's cap on a tick's planning budget: a larger
// start.planner.time_limit is refused, and the default budget is at most the cap. max_tick_work
// (> 0) caps a tick's planning work (CheckTickWork, for the tasks the start lists). Both bound
// how long one session can hold a planning worker that every other session shares.
[[nodiscard]] grpc::Status ParseSessionStart(const v1::SessionStart& start, SessionSettings* out,
                                             double max_tick_time = kDefaultMaxTickTime,
                                             double max_tick_work = kDefaultMaxTickWork);

// The settings as the client sees them (SessionStarted fields).
void ToProto(const PlannerSettings& planner, v1::PlannerParameters* out);
void ToProto(const OccupancyStreamParams& params, v1::OccupancyStreamOptions* out);

// The core planner parameters of the settings (predicted-occupancy mode, one planning thread per
// session: the server's planning pool is the parallelism).
[[nodiscard]] planning::ReplannerParams ToReplannerParams(const SessionSettings& settings);

// How the API names a STOMP outcome: solved, infeasible (also for a start, goal or input STOMP
// rejects), timed out, cancelled.
[[nodiscard]] v1::PlanStatus ToPlanStatus(planning::StompStatus status);

// Largest inline scene (start.scene_json), bytes: a table-top cell with hundreds of obstacles
// takes a few tens of kilobytes.
inline constexpr size_t kMaxSceneJsonBytes = size_t{1} << 20;

// INVALID_ARGUMENT naming `field`.positions / .time for a pose with other than 12 values, a
// non-finite value, a value outside the human model's range (motion::ImplausibleReason) or a time
// that is not finite or beyond +-session::kMaxSessionTime; OK otherwise.
[[nodiscard]] grpc::Status CheckPose(const v1::HumanPose& pose, const std::string& field);

// INVALID_ARGUMENT naming `field` for a tick time that is not finite or beyond
// +-session::kMaxSessionTime; OK otherwise.
[[nodiscard]] grpc::Status CheckTickTime(double time, const std::string& field);

// INVALID_ARGUMENT for a robot state with no positions or more than planning::kMaxDof, a
// velocity vector of another size, a value that is not finite or beyond +-1e4 (rad, rad/s), a
// time as CheckTickTime refuses, or joint names of another count; OK otherwise (the session's
// robot checks the joint count, names and limits).
[[nodiscard]] grpc::Status CheckRobotState(const v1::RobotState& state, const std::string& field);

// INVALID_ARGUMENT naming `field`.positions / .joint_names when `positions` is not one value per
// joint of the robot or `names` is neither empty nor the robot's joint names in order.
[[nodiscard]] grpc::Status CheckJointVector(const Eigen::Ref<const Eigen::VectorXd>& positions,
                                            const std::vector<std::string>& names,
                                            const std::vector<std::string>& robot_joints,
                                            const std::string& field);

}  // namespace foresight::server
