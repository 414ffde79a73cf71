#pragma once

#include <grpcpp/support/status.h>

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/planning/replanner.h"
#include "core/planning/stomp.h"
#include "core/session/session.h"
#include "foresight/v1/planning_service.pb.h"

namespace foresight::server {

// The planner parameters of a session with every default filled in (PlannerParameters).
struct PlannerSettings {
  int waypoints = 32;                // STOMP waypoints, start and goal included, [7, 1000]
  int iterations = 50;               // STOMP iterations per task per tick, [1, 10000]
  int rollouts = 10;                 // noisy rollouts per iteration, [1, 1000]
  double trajectory_duration = 4.0;  // nominal start-to-goal time of a plan, s, (0, 600]
  double occupancy_weight = 1.0;     // weight of the predicted-occupancy term, >= 0
  double obstacle_weight = 1000.0;   // weight of the static-obstacle penetration, >= 0
  double smoothness_weight = 0.01;   // weight of the squared accelerations, >= 0
  double obstacle_margin = 0.03;     // clearance where the obstacle cost starts, m, [0, 1]
  double time_limit = 0.1;           // planning budget of one tick, s, (0, server cap <= 60]
  double length_weight = 0.05;       // weight of the joint-space path length, per rad, >= 0
};

// A validated SessionStart with every default filled in.
struct SessionSettings {
  std::string model_id;
  std::string scene_id;  // exactly one of scene_id and scene_json is set
  std::string scene_json;
  std::vector<planning::ReplannerTask> tasks;  // empty goal = the scene's goal of that name
  Eigen::VectorXd start_state;                 // empty = the scene's start, rad
  PlannerSettings planner;
  v1::TickMode tick_mode = v1::TICK_MODE_TIMED;
  double tick_period = 0.1;  // s, (0, 10]
  uint64_t seed = 0;
  float threshold = 0.05f;     // occupancy stream threshold, (0, 1]
  float epsilon = 0.01f;       // resend when changed by more than this, [0, 1)
  int keyframe_interval = 50;  // ticks between unrequested keyframes, [1, 100000]
  session::Execution execution = session::Execution::kSimulated;
  std::string label;  // <= 128 bytes
};

// Default planning budget of a tick when the client sets none: the tick period in
// TICK_MODE_TIMED; in TICK_MODE_CLIENT a generous 10 s, because a tick cut short by its deadline
// depends on the machine's speed and would break deterministic replay.
inline constexpr double kClientModeDefaultTimeLimit = 10.0;

// The server's default cap on one tick's planning budget (foresight-server --max-tick-time), s.
inline constexpr double kDefaultMaxTickTime = 10.0;

// Validates `start` (every field, against the ranges of planning_service.proto) and fills in the
// defaults. INVALID_ARGUMENT with a google.rpc.BadRequest violation per offending field
// ("start.planner.waypoints", "start.tasks[1].goal_positions[3]", ...); OK otherwise. Scene and
// model existence are not checked here (the caller looks them up).
// max_tick_time (s, > 0) is the server's cap on a tick's planning budget: a larger
// start.planner.time_limit is refused, and the default budget is at most the cap. It bounds how
// long one session can hold a planning worker that every other session shares.
[[nodiscard]] grpc::Status ParseSessionStart(const v1::SessionStart& start, SessionSettings* out,
                                             double max_tick_time = kDefaultMaxTickTime);

// The settings as the client sees them (SessionStarted fields).
void ToProto(const PlannerSettings& planner, v1::PlannerParameters* out);
void ToProto(const SessionSettings& settings, v1::OccupancyStreamOptions* out);

// The core planner parameters of the settings (predicted-occupancy mode, one planning thread per
// session: the server's planning pool is the parallelism).
[[nodiscard]] planning::ReplannerParams ToReplannerParams(const SessionSettings& settings);

// How the API names a STOMP outcome: solved, infeasible (also for a start, goal or input STOMP
// rejects), timed out, cancelled.
[[nodiscard]] v1::PlanStatus ToPlanStatus(planning::StompStatus status);

// INVALID_ARGUMENT naming `field`.positions / .time for a pose with other than 12 values or a
// non-finite value; OK otherwise.
[[nodiscard]] grpc::Status CheckPose(const v1::HumanPose& pose, const std::string& field);

// INVALID_ARGUMENT for a robot state with other than one position per arm joint, a velocity
// vector of another size, a non-finite value, or joint names that differ from the robot's;
// OK otherwise (joint limits are the session's to check).
[[nodiscard]] grpc::Status CheckRobotState(const v1::RobotState& state, const std::string& field);

// The robot's joint names, in robot joint order.
[[nodiscard]] std::vector<std::string> RobotJointNames();

}  // namespace foresight::server
