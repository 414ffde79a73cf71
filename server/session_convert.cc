#include "server/session_convert.h"

#include <cmath>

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
  const Eigen::Isometry3d& X_WB = scene.robot.X_WB;
  ToProto(planning::YawPose{X_WB.translation().x(), X_WB.translation().y(), X_WB.translation().z(),
                            std::atan2(X_WB(1, 0), X_WB(0, 0))},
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
  if (scene.robot.model) {
    for (const planning::JointInfo& j : scene.robot.model->joints)
      out->add_robot_joint_names(j.name);
  }
}

void FillSessionStarted(const std::string& session_id, const StoredModel& model,
                        const std::string& scene_name, const planning::Scene& scene,
                        const planning::RobotModel& robot,
                        const std::vector<planning::ReplannerTask>& tasks,
                        const SessionSettings& settings, v1::SessionStarted* out) {
  out->set_session_id(session_id);
  ToProto(model, out->mutable_model());
  out->set_scene_name(scene_name);
  for (const std::string& name : robot.joint_names()) out->add_robot_joint_names(name);
  const planning::RobotDescription& d = robot.description();
  v1::RobotInfo* info = out->mutable_robot();
  info->set_name(d.name);
  info->set_base_link(d.base_link);
  info->set_tip_link(d.tip_link);
  info->set_collision_spheres(static_cast<int32_t>(d.spheres.size()));
  info->set_sphere_tolerance(d.sphere_tolerance);
  info->set_default_acceleration(d.default_acceleration);
  for (const planning::JointInfo& j : d.joints) {
    v1::RobotJoint* joint = info->add_joints();
    joint->set_name(j.name);
    joint->set_type(planning::ToString(j.type));
    joint->set_lower(j.lower);
    joint->set_upper(j.upper);
    joint->set_velocity(j.velocity);
    joint->set_acceleration(j.acceleration);
    joint->set_acceleration_source(j.acceleration_source);
  }
  for (const planning::ReplannerTask& task : tasks) {
    v1::RobotTask* t = out->add_tasks();
    t->set_name(task.name);
    for (Eigen::Index j = 0; j < task.goal.size(); ++j) t->add_goal_positions(task.goal[j]);
  }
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

void ToProto(const planning::TimedTrajectory& trajectory, double start_s,
             const std::vector<std::string>& joint_names, v1::RobotTrajectory* out) {
  for (const std::string& j : joint_names) out->add_joint_names(j);
  for (int i = 0; i < trajectory.points(); ++i) {
    v1::TrajectoryPoint* point = out->add_points();
    point->set_time(start_s + trajectory.times[i]);
    for (int j = 0; j < trajectory.joints(); ++j) {
      point->add_positions(trajectory.positions(j, i));
      point->add_velocities(trajectory.velocities(j, i));
      point->add_accelerations(trajectory.accelerations(j, i));
    }
  }
}

void FillTickUpdate(const session::SessionTick& tick, const TickCounters& counters,
                    const std::vector<std::string>& joints, v1::TickUpdate* out) {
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
    // A plan STOMP solved that fails its timing or final check cannot be executed: infeasible.
    c->set_status(p.result.valid && !p.executable() ? v1::PLAN_STATUS_INFEASIBLE
                                                    : ToPlanStatus(p.result.status));
    c->set_total(p.breakdown.total);
    c->set_occupancy(p.breakdown.interference);
    c->set_obstacle(p.breakdown.obstacle);
    c->set_smoothness(p.breakdown.smoothness);
    c->set_length(p.breakdown.length);
    c->set_iterations(p.result.iterations);
  }
  if (plan.best_task >= 0 && plan.best_task < static_cast<int>(plan.tasks.size())) {
    const planning::TaskPlan& p = plan.tasks[static_cast<size_t>(plan.best_task)];
    if (p.trajectory.points() >= 2) {
      v1::TaskPlan* best = out->mutable_best();
      best->set_task_index(plan.best_task);
      best->set_task_name(p.name);
      ToProto(p.trajectory, tick.time, joints, best->mutable_trajectory());
    }
  }
  v1::RobotState* rs = out->mutable_robot_state();
  rs->set_time(tick.time);
  for (Eigen::Index j = 0; j < plan.start.size(); ++j) rs->add_positions(plan.start[j]);
  for (Eigen::Index j = 0; j < plan.start_velocity.size(); ++j) {
    rs->add_velocities(plan.start_velocity[j]);
  }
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
