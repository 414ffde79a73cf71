#include "server/session_convert.h"

#include "server/convert.h"

namespace foresight::server {

namespace {

void ToProto(const planning::YawPose& pose, v1::YawPose* out) {
  out->set_x(pose.x);
  out->set_y(pose.y);
  out->set_z(pose.z);
  out->set_yaw(pose.yaw);
}

void ToProto(const Eigen::Vector3d& p, v1::Vector3* out) {
  out->set_x(p.x());
  out->set_y(p.y());
  out->set_z(p.z());
}

void AddTask(const std::string& name, const Eigen::VectorXd& goal, v1::RobotTask* out) {
  out->set_name(name);
  for (Eigen::Index j = 0; j < goal.size(); ++j) out->add_goal_positions(goal[j]);
}

}  // namespace

void ToProto(const planning::Scene& scene, v1::SceneFrames* out) {
  ToProto(scene.human_frame, out->mutable_human_frame());
  ToProto(scene.human_pelvis, out->mutable_human_pelvis());
  ToProto(planning::YawPose{scene.robot.x, scene.robot.y, 0.0, scene.robot.yaw},
          out->mutable_robot_base());
  ToProto(scene.workspace.min(), out->mutable_workspace_min());
  ToProto(scene.workspace.max(), out->mutable_workspace_max());
}

void ToProto(const planning::Scene& scene, const std::string& scene_id, v1::Scene* out) {
  out->set_scene_id(scene_id);
  out->set_name(scene.name);
  out->set_description(scene.description);
  ToProto(scene, out->mutable_frames());
  for (const planning::TaskGoal& goal : scene.goals)
    AddTask(goal.name, goal.configuration, out->add_tasks());
  for (Eigen::Index j = 0; j < scene.start.size(); ++j) out->add_start_positions(scene.start[j]);
  for (const std::string& name : RobotJointNames()) out->add_robot_joint_names(name);
}

void FillSessionStarted(const std::string& session_id, const StoredModel& model,
                        const std::string& scene_name, const planning::Scene& scene,
                        const std::vector<planning::ReplannerTask>& tasks,
                        const SessionSettings& settings, v1::SessionStarted* out) {
  out->set_session_id(session_id);
  ToProto(model, out->mutable_model());
  out->set_scene_name(scene_name);
  for (const std::string& name : RobotJointNames()) out->add_robot_joint_names(name);
  for (const planning::ReplannerTask& task : tasks) AddTask(task.name, task.goal, out->add_tasks());
  out->set_tick_mode(settings.tick_mode);
  out->set_tick_period(settings.tick_period);
  out->set_execution(settings.execution == session::Execution::kReported
                         ? v1::EXECUTION_MODE_REPORTED
                         : v1::EXECUTION_MODE_SIMULATED);
  out->set_seed(settings.seed);
  ToProto(settings.occupancy, out->mutable_occupancy());
  ToProto(settings.planner, out->mutable_planner());
  out->set_keypoint_joint_set(settings.keypoints.joints.name);
  for (const motion::JointSet::Joint& j : settings.keypoints.joints.joints) {
    out->add_keypoint_joint_names(j.name);
  }
  ToProto(scene, out->mutable_frames());
}

std::vector<double> WaypointTimes(const planning::TaskPlan& plan, double start_s,
                                  double nominal_duration_s) {
  const Eigen::Index cols = plan.result.trajectory.cols();
  std::vector<double> times;
  if (cols < 2) return times;
  const double intervals = static_cast<double>(cols - 1);
  double dt = plan.duration > 0.0 ? plan.duration / intervals : plan.result.dt;
  if (!(dt > 0.0)) dt = nominal_duration_s / intervals;
  times.reserve(static_cast<size_t>(cols));
  for (Eigen::Index i = 0; i < cols; ++i) times.push_back(start_s + static_cast<double>(i) * dt);
  return times;
}

void FillTickUpdate(const session::SessionTick& tick, const TickCounters& counters,
                    double nominal_duration_s, v1::TickUpdate* out) {
  const std::vector<std::string> joints = RobotJointNames();
  out->set_tick(static_cast<uint64_t>(tick.tick) + counters.tick_offset);
  out->set_time(tick.time);
  out->set_last_seq(counters.last_seq);
  out->set_poses_received(counters.poses_received);
  for (Eigen::Index c = 0; c < tick.posterior.size(); ++c)
    out->add_class_probabilities(tick.posterior[c]);
  const planning::TickResult& plan = tick.plan;
  for (size_t k = 0; k < plan.tasks.size(); ++k) {
    const planning::TaskPlan& p = plan.tasks[k];
    v1::TaskCost* c = out->add_task_costs();
    c->set_task_index(static_cast<int32_t>(k));
    c->set_task_name(p.name);
    c->set_status(ToPlanStatus(p.result.status));
    c->set_total(p.breakdown.total);
    c->set_occupancy(p.breakdown.interference);
    c->set_obstacle(p.breakdown.obstacle);
    c->set_smoothness(p.breakdown.smoothness);
    c->set_length(p.breakdown.length);
    c->set_iterations(p.result.iterations);
  }
  if (plan.best_task >= 0 && plan.best_task < static_cast<int>(plan.tasks.size())) {
    const planning::TaskPlan& p = plan.tasks[static_cast<size_t>(plan.best_task)];
    const std::vector<double> times = WaypointTimes(p, tick.time, nominal_duration_s);
    if (!times.empty()) {
      const Eigen::MatrixXd& q = p.result.trajectory;
      v1::TaskPlan* best = out->mutable_best();
      best->set_task_index(plan.best_task);
      best->set_task_name(p.name);
      v1::RobotTrajectory* traj = best->mutable_trajectory();
      for (const std::string& j : joints) traj->add_joint_names(j);
      for (Eigen::Index i = 0; i < q.cols(); ++i) {
        v1::TrajectoryPoint* point = traj->add_points();
        point->set_time(times[static_cast<size_t>(i)]);
        for (Eigen::Index j = 0; j < q.rows(); ++j) point->add_positions(q(j, i));
      }
    }
  }
  v1::RobotState* rs = out->mutable_robot_state();
  rs->set_time(tick.time);
  for (Eigen::Index j = 0; j < plan.start.size(); ++j) rs->add_positions(plan.start[j]);
  for (const std::string& j : joints) rs->add_joint_names(j);
}

void ToProto(const OccupancyMessage& message, v1::OccupancyUpdate* out) {
  out->set_threshold(message.threshold);
  out->set_keyframe(message.keyframe);
  out->set_base_version(message.base_version);
  out->set_version(message.version);
  out->mutable_voxel_indices()->Reserve(static_cast<int>(message.voxels.size()));
  out->mutable_probabilities()->Reserve(static_cast<int>(message.voxels.size()));
  for (const occupancy::VoxelProbability& v : message.voxels) {
    out->add_voxel_indices(static_cast<uint32_t>(v.index));
    out->add_probabilities(v.probability);
  }
}

}  // namespace foresight::server
