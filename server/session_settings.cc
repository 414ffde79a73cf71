#include "server/session_settings.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>
#include <string>

#include "core/common/demand.h"
#include "core/motion/library.h"
#include "core/motion/trajectory.h"
#include "core/planning/robot_model.h"
#include "server/errors.h"
#include "server/model_store.h"

namespace foresight::server {
namespace {

constexpr size_t kMaxLabelBytes = 128;
constexpr size_t kMaxTaskNameBytes = 128;
constexpr int kMaxTasks = 64;
// Joint values, rad, and velocities, rad/s: continuous joints may have turned many times, but no
// arm reaches this.
constexpr double kMaxJointMagnitude = 1e4;

std::string Str(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// Checks an optional integer field against [lo, hi]; fills *out when set and valid.
void CheckInt(bool has, int32_t value, int lo, int hi, const std::string& field, int* out,
              FieldViolations* v) {
  if (!has) return;
  if (value < lo || value > hi) {
    v->Add(field, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
                      std::to_string(value));
    return;
  }
  *out = value;
}

// Checks an optional double: finite, > lo (or >= lo when `closed`), <= hi.
void CheckDouble(bool has, double value, double lo, bool closed, double hi,
                 const std::string& field, double* out, FieldViolations* v) {
  if (!has) return;
  const bool above = closed ? value >= lo : value > lo;
  if (!std::isfinite(value) || !above || value > hi) {
    v->Add(field, std::string("must be finite and in ") + (closed ? "[" : "(") + Str(lo) + ", " +
                      Str(hi) + "], got " + Str(value));
    return;
  }
  *out = value;
}

// Finite joint values within +-kMaxJointMagnitude, `expected` of them (-1: between 1 and
// planning::kMaxDof, the robot's joint count being checked once its scene is loaded); adds
// violations under `field`.
void CheckVector(const google::protobuf::RepeatedField<double>& values, int expected,
                 const std::string& field, FieldViolations* v) {
  if (expected < 0 && (values.size() < 1 || values.size() > planning::kMaxDof)) {
    v->Add(field, "must hold one value per robot joint (1 to " + std::to_string(planning::kMaxDof) +
                      "), got " + std::to_string(values.size()));
    return;
  }
  if (expected >= 0 && values.size() != expected) {
    v->Add(field, "must hold " + std::to_string(expected) + " values, got " +
                      std::to_string(values.size()));
    return;
  }
  for (int i = 0; i < values.size(); ++i) {
    if (!(std::abs(values[i]) <= kMaxJointMagnitude)) {
      v->Add(field + "[" + std::to_string(i) + "]",
             "must be finite and within +-" + Str(kMaxJointMagnitude) + ", got " + Str(values[i]));
    }
  }
}

// A finite session-clock time within +-session::kMaxSessionTime; adds a violation for `field`.
void CheckTime(double time, const std::string& field, FieldViolations* v) {
  if (!(std::abs(time) <= session::kMaxSessionTime)) {
    v->Add(field,
           "must be finite and within +-" + Str(session::kMaxSessionTime) + " s, got " + Str(time));
  }
}

Eigen::VectorXd ToVector(const google::protobuf::RepeatedField<double>& values) {
  Eigen::VectorXd out(values.size());
  for (int i = 0; i < values.size(); ++i) out[i] = values[i];
  return out;
}

}  // namespace

double TickWork(const PlannerSettings& planner, int tasks) {
  const planning::StompParams& p = planner.stomp;
  return static_cast<double>(p.iterations) * p.rollouts * p.waypoints * tasks;
}

grpc::Status CheckTickWork(const SessionSettings& settings, int tasks, double max_tick_work) {
  const double work = TickWork(settings.planner, tasks);
  if (work <= max_tick_work) return grpc::Status::OK;
  const planning::StompParams& p = settings.planner.stomp;
  return InvalidField("start.planner",
                      "a tick's planning work, iterations x rollouts x waypoints x tasks = " +
                          std::to_string(p.iterations) + " x " + std::to_string(p.rollouts) +
                          " x " + std::to_string(p.waypoints) + " x " + std::to_string(tasks) +
                          " = " + Str(work) + ", exceeds this server's cap of " +
                          Str(max_tick_work) + " (--max-tick-work): lower one of them");
}

grpc::Status ParseSessionStart(const v1::SessionStart& start, SessionSettings* out,
                               double max_tick_time, double max_tick_work) {
  FORESIGHT_DEMAND(max_tick_time > 0.0 && max_tick_work > 0.0);
  FieldViolations v;
  SessionSettings s;
  s.model_id = start.model_id();
  if (s.model_id.empty()) {
    v.Add("start.model_id", "required");
  } else if (!ModelStore::IsValidId(s.model_id)) {
    v.Add("start.model_id",
          Quoted(s.model_id) + " is not a valid id ([A-Za-z0-9][A-Za-z0-9._-]{0,63})");
  }

  switch (start.scene_case()) {
    case v1::SessionStart::kSceneId:
      s.scene_id = start.scene_id();
      if (s.scene_id.empty()) {
        v.Add("start.scene_id", "must not be empty");
      } else if (!ModelStore::IsValidId(s.scene_id)) {
        v.Add("start.scene_id",
              Quoted(s.scene_id) + " is not a valid scene id ([A-Za-z0-9][A-Za-z0-9._-]{0,63})");
      }
      break;
    case v1::SessionStart::kSceneJson:
      s.scene_json = start.scene_json();
      if (s.scene_json.empty()) v.Add("start.scene_json", "must not be empty");
      if (s.scene_json.size() > kMaxSceneJsonBytes) {
        v.Add("start.scene_json", "at most " + std::to_string(kMaxSceneJsonBytes) + " bytes, got " +
                                      std::to_string(s.scene_json.size()));
      }
      break;
    case v1::SessionStart::SCENE_NOT_SET:
      v.Add("start.scene", "one of scene_id or scene_json is required");
      break;
  }

  if (start.tasks_size() > kMaxTasks) {
    v.Add("start.tasks", "at most " + std::to_string(kMaxTasks) + " tasks, got " +
                             std::to_string(start.tasks_size()));
  }
  std::set<std::string> names;
  for (int k = 0; k < start.tasks_size() && k < kMaxTasks; ++k) {
    const v1::RobotTask& t = start.tasks(k);
    const std::string field = "start.tasks[" + std::to_string(k) + "]";
    if (t.name().empty()) v.Add(field + ".name", "required");
    if (t.name().size() > kMaxTaskNameBytes) {
      v.Add(field + ".name", "at most " + std::to_string(kMaxTaskNameBytes) + " bytes, got " +
                                 std::to_string(t.name().size()));
    } else if (!names.insert(t.name()).second) {
      v.Add(field + ".name", "duplicate task name " + Quoted(t.name()));
    }
    if (t.goal_positions_size() > 0)
      CheckVector(t.goal_positions(), -1, field + ".goal_positions", &v);
    s.tasks.push_back(planning::ReplannerTask{t.name(), ToVector(t.goal_positions())});
  }

  if (start.has_start_state()) {
    const v1::RobotState& st = start.start_state();
    CheckVector(st.positions(), -1, "start.start_state.positions", &v);
    // A resumed session continues a robot in motion (the last TickUpdate.robot_state).
    if (st.velocities_size() != 0) {
      CheckVector(st.velocities(), st.positions_size(), "start.start_state.velocities", &v);
    }
    s.start_velocity = ToVector(st.velocities());
    s.start_joint_names.assign(st.joint_names().begin(), st.joint_names().end());
    s.start_state = ToVector(st.positions());
  }

  switch (start.tick_mode()) {
    case v1::TICK_MODE_UNSPECIFIED:
    case v1::TICK_MODE_TIMED:
      s.tick_mode = v1::TICK_MODE_TIMED;
      break;
    case v1::TICK_MODE_CLIENT:
      s.tick_mode = v1::TICK_MODE_CLIENT;
      break;
    default:
      v.Add("start.tick_mode", "unknown tick mode " + std::to_string(start.tick_mode()));
  }
  switch (start.execution()) {
    case v1::EXECUTION_MODE_UNSPECIFIED:
    case v1::EXECUTION_MODE_SIMULATED:
      s.execution = session::Execution::kSimulated;
      break;
    case v1::EXECUTION_MODE_REPORTED:
      s.execution = session::Execution::kReported;
      break;
    default:
      v.Add("start.execution", "unknown execution mode " + std::to_string(start.execution()));
  }

  if (start.tick_period() != 0.0) {
    CheckDouble(true, start.tick_period(), 0.0, false, 10.0, "start.tick_period", &s.tick_period,
                &v);
  }
  s.seed = start.seed();

  const v1::OccupancyStreamOptions& occ = start.occupancy();
  if (occ.threshold() != 0.f) {
    if (!(std::isfinite(occ.threshold()) && occ.threshold() > 0.f && occ.threshold() <= 1.f)) {
      v.Add("start.occupancy.threshold", "must be in (0, 1], got " + Str(occ.threshold()));
    } else {
      s.occupancy.threshold = occ.threshold();
    }
  }
  if (occ.epsilon() != 0.f) {
    if (!(std::isfinite(occ.epsilon()) && occ.epsilon() > 0.f && occ.epsilon() < 1.f)) {
      v.Add("start.occupancy.epsilon", "must be in [0, 1), got " + Str(occ.epsilon()));
    } else {
      s.occupancy.epsilon = occ.epsilon();
    }
  }
  if (occ.keyframe_interval() != 0) {
    CheckInt(true, occ.keyframe_interval(), 1, 100000, "start.occupancy.keyframe_interval",
             &s.occupancy.keyframe_interval, &v);
  }

  ParseKeypointOptions(start.keypoints(), &s.keypoints, &v);
  if (start.label().size() > kMaxLabelBytes) {
    v.Add("start.label", "at most " + std::to_string(kMaxLabelBytes) + " bytes, got " +
                             std::to_string(start.label().size()));
  } else {
    s.label = start.label();
  }

  const v1::PlannerParameters& p = start.planner();
  PlannerSettings& ps = s.planner;
  CheckInt(p.has_waypoints(), p.waypoints(), 7, 1000, "start.planner.waypoints",
           &ps.stomp.waypoints, &v);
  CheckInt(p.has_iterations(), p.iterations(), 1, 10000, "start.planner.iterations",
           &ps.stomp.iterations, &v);
  CheckInt(p.has_rollouts(), p.rollouts(), 1, 1000, "start.planner.rollouts", &ps.stomp.rollouts,
           &v);
  CheckDouble(p.has_trajectory_duration(), p.trajectory_duration(), 0.0, false, 600.0,
              "start.planner.trajectory_duration", &ps.stomp.duration, &v);
  constexpr double kMaxWeight = 1e9;
  CheckDouble(p.has_occupancy_weight(), p.occupancy_weight(), 0.0, true, kMaxWeight,
              "start.planner.occupancy_weight", &ps.cost.interference_weight, &v);
  CheckDouble(p.has_obstacle_weight(), p.obstacle_weight(), 0.0, true, kMaxWeight,
              "start.planner.obstacle_weight", &ps.cost.obstacle_weight, &v);
  CheckDouble(p.has_smoothness_weight(), p.smoothness_weight(), 0.0, true, kMaxWeight,
              "start.planner.smoothness_weight", &ps.cost.smoothness_weight, &v);
  CheckDouble(p.has_obstacle_margin(), p.obstacle_margin(), 0.0, true, 1.0,
              "start.planner.obstacle_margin", &ps.cost.clearance, &v);
  CheckDouble(p.has_length_weight(), p.length_weight(), 0.0, true, kMaxWeight,
              "start.planner.length_weight", &ps.cost.length_weight, &v);
  CheckDouble(p.has_velocity_scale(), p.velocity_scale(), 0.0, false, 1.0,
              "start.planner.velocity_scale", &ps.timing.velocity_scale, &v);
  CheckDouble(p.has_acceleration_scale(), p.acceleration_scale(), 0.0, false, 1.0,
              "start.planner.acceleration_scale", &ps.timing.acceleration_scale, &v);
  CheckDouble(p.has_collision_check_step(), p.collision_check_step(), 0.001, true, 0.5,
              "start.planner.collision_check_step", &ps.cost.max_sphere_step, &v);
  const bool timed = s.tick_mode == v1::TICK_MODE_TIMED;
  ps.time_limit =
      std::min(timed ? kTimedDefaultBudgetShare * s.tick_period : kClientModeDefaultTimeLimit,
               max_tick_time);
  if (p.has_time_limit()) {
    const double mode_hi = timed ? s.tick_period : 60.0;
    if (std::isfinite(p.time_limit()) && p.time_limit() > max_tick_time &&
        p.time_limit() <= mode_hi) {
      v.Add("start.planner.time_limit", "must be at most this server's per-tick cap of " +
                                            Str(max_tick_time) + " s (--max-tick-time), got " +
                                            Str(p.time_limit()));
    } else {
      CheckDouble(true, p.time_limit(), 0.0, false, mode_hi, "start.planner.time_limit",
                  &ps.time_limit, &v);
    }
  }

  if (!v.empty()) return v.ToStatus();
  if (!s.tasks.empty()) {
    grpc::Status work = CheckTickWork(s, static_cast<int>(s.tasks.size()), max_tick_work);
    if (!work.ok()) return work;
  }
  *out = std::move(s);
  return grpc::Status::OK;
}

void ToProto(const PlannerSettings& planner, v1::PlannerParameters* out) {
  out->set_waypoints(planner.stomp.waypoints);
  out->set_iterations(planner.stomp.iterations);
  out->set_rollouts(planner.stomp.rollouts);
  out->set_trajectory_duration(planner.stomp.duration);
  out->set_occupancy_weight(planner.cost.interference_weight);
  out->set_obstacle_weight(planner.cost.obstacle_weight);
  out->set_smoothness_weight(planner.cost.smoothness_weight);
  out->set_obstacle_margin(planner.cost.clearance);
  out->set_time_limit(planner.time_limit);
  out->set_length_weight(planner.cost.length_weight);
  out->set_velocity_scale(planner.timing.velocity_scale);
  out->set_acceleration_scale(planner.timing.acceleration_scale);
  out->set_collision_check_step(planner.cost.max_sphere_step);
}

void ToProto(const OccupancyStreamParams& params, v1::OccupancyStreamOptions* out) {
  out->set_threshold(params.threshold);
  out->set_epsilon(params.epsilon);
  out->set_keyframe_interval(params.keyframe_interval);
}

planning::ReplannerParams ToReplannerParams(const SessionSettings& settings) {
  planning::ReplannerParams r;
  r.stomp = settings.planner.stomp;
  r.stomp.seed = settings.seed;
  r.cost = settings.planner.cost;
  r.timing = settings.planner.timing;
  r.mode = planning::InterferenceMode::kPredicted;
  r.tick_duration = settings.tick_period;
  r.threads = 1;
  r.seed = settings.seed;
  return r;
}

v1::PlanStatus ToPlanStatus(planning::StompStatus status) {
  switch (status) {
    case planning::StompStatus::kSolved:
      return v1::PLAN_STATUS_SOLVED;
    case planning::StompStatus::kOutOfTime:
      return v1::PLAN_STATUS_TIMED_OUT;
    case planning::StompStatus::kCancelled:
      return v1::PLAN_STATUS_CANCELLED;
    case planning::StompStatus::kInfeasible:
    case planning::StompStatus::kInvalidInput:
    case planning::StompStatus::kStartInCollision:
    case planning::StompStatus::kGoalInCollision:
      return v1::PLAN_STATUS_INFEASIBLE;
  }
  return v1::PLAN_STATUS_UNSPECIFIED;
}

grpc::Status CheckPose(const v1::HumanPose& pose, const std::string& field) {
  FieldViolations v;
  CheckTime(pose.time(), field + ".time", &v);
  if (pose.positions_size() != motion::kHumanDof) {
    v.Add(field + ".positions",
          "must hold the 12 DoF, got " + std::to_string(pose.positions_size()) + " values");
  } else {
    bool finite = true;
    for (int d = 0; d < motion::kHumanDof; ++d) {
      if (!std::isfinite(pose.positions(d))) {
        finite = false;
        v.Add(field + ".positions[" + std::to_string(d) + "]",
              std::string(motion::HumanDofNames()[d]) + " must be finite, got " +
                  Str(pose.positions(d)));
      }
    }
    if (finite) {
      // One value far outside the human model's range would overflow every class's score.
      const std::string implausible = motion::ImplausibleReason(
          Eigen::Map<const Eigen::VectorXd>(pose.positions().data(), motion::kHumanDof));
      if (!implausible.empty()) v.Add(field + ".positions", implausible);
    }
  }
  return v.empty() ? grpc::Status::OK : v.ToStatus();
}

grpc::Status CheckTickTime(double time, const std::string& field) {
  FieldViolations v;
  CheckTime(time, field, &v);
  return v.empty() ? grpc::Status::OK : v.ToStatus();
}

grpc::Status CheckRobotState(const v1::RobotState& state, const std::string& field) {
  FieldViolations v;
  CheckTime(state.time(), field + ".time", &v);
  CheckVector(state.positions(), -1, field + ".positions", &v);
  if (state.velocities_size() != 0)
    CheckVector(state.velocities(), state.positions_size(), field + ".velocities", &v);
  if (state.joint_names_size() != 0 && state.joint_names_size() != state.positions_size()) {
    v.Add(field + ".joint_names", "must be empty or the robot's joint names in order");
  }
  return v.empty() ? grpc::Status::OK : v.ToStatus();
}

grpc::Status CheckJointVector(const Eigen::Ref<const Eigen::VectorXd>& positions,
                              const std::vector<std::string>& names,
                              const std::vector<std::string>& robot_joints,
                              const std::string& field) {
  FieldViolations v;
  if (positions.size() != static_cast<Eigen::Index>(robot_joints.size())) {
    v.Add(field + ".positions", "must hold " + std::to_string(robot_joints.size()) +
                                    " values (one per robot joint), got " +
                                    std::to_string(positions.size()));
  }
  if (!names.empty() && names != robot_joints) {
    std::string list;
    for (const std::string& n : robot_joints) list += (list.empty() ? "" : ", ") + n;
    v.Add(field + ".joint_names",
          "must be empty or the robot's joint names in order (" + list + ")");
  }
  return v.empty() ? grpc::Status::OK : v.ToStatus();
}

}  // namespace foresight::server
