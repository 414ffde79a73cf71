#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/planning/geometry.h"
#include "core/planning/robot_description.h"
#include "core/planning/robot_model.h"
#include "core/planning/signed_distance_field.h"

namespace foresight::planning {

// A planar-yaw pose: position (m) and heading about world z (rad).
struct YawPose {
  double x = 0.0;    // m
  double y = 0.0;    // m
  double z = 0.0;    // m
  double yaw = 0.0;  // rad
  [[nodiscard]] Eigen::Isometry3d ToIsometry() const;
};

// A named joint-space goal of one robot task (e.g. reach above a cup).
struct TaskGoal {
  std::string name;
  Eigen::VectorXd configuration;  // one value per chain joint, rad or m, within limits
  // World position the tip link reaches at `configuration`, m, when the scene states it (the
  // loader then checks it against forward kinematics).
  std::optional<Eigen::Vector3d> tool_position_W;
};

// The robot of a scene: which arm (a URDF and the chain from base_link to tip_link), the
// joints held still, and where its base link is mounted in the world.
struct SceneRobot {
  std::string urdf;         // as the scene names it (e.g. "package://..."), or "inline"
  std::string description;  // the description file as named, "inline", or "" (none)
  std::string base_link;
  std::string tip_link;
  std::map<std::string, double> joint_positions;           // held joints, rad or m
  Eigen::Isometry3d X_WB = Eigen::Isometry3d::Identity();  // base link in the world
  std::shared_ptr<const RobotDescription> model;           // loaded (immutable)
};

// Where a scene's robot files are looked for, and the caps of loading them.
struct RobotLoadOptions {
  RobotSearchPath search_path = DefaultRobotSearchPath();
  RobotDescriptionParams params;
};

// A table-top scene loaded from a JSON file under scenes/ (format described in
// scenes/README.md). All obstacles are expressed in the world frame after loading.
struct Scene {
  std::string name;
  std::string description;
  std::string path;                   // file it was loaded from ("" when parsed from text)
  Eigen::AlignedBox3d workspace;      // bounds of the cell, world, m
  std::vector<Primitive> obstacles;   // static primitives, world frame (robot-body ones included)
  std::vector<OctreeSource> octrees;  // static OctoMap obstacles, resolved absolute paths
  YawPose human_pelvis;               // the person's pelvis in the world (rest pose)
  // Transform from the human motion library's recording frame to the world:
  // p_W = human_frame.ToIsometry() * p_recording.
  YawPose human_frame;
  SceneRobot robot;                                          // the arm and its mounting
  Eigen::VectorXd start;                                     // start configuration, rad
  std::vector<TaskGoal> goals;                               // task goals, in file order
  std::optional<Eigen::AlignedBox3d> distance_field_bounds;  // explicit SDF box, world, m
  DistanceFieldParams distance_field;                        // SDF sampling

  // Index of the goal called `name`; throws std::invalid_argument listing the known names.
  [[nodiscard]] int GoalIndex(const std::string& name) const;
};

// Largest scene file LoadScene reads, bytes.
inline constexpr uintmax_t kMaxSceneFileBytes = uintmax_t{16} << 20;

// Loads and validates a scene file. Throws std::invalid_argument naming the file (as `source`,
// default `path`) and the JSON pointer of the offending field (e.g. "scenes/x.json:
// /robot/start/3: ...") for a file over kMaxSceneFileBytes, a syntax error, an unknown key, a
// missing field, a wrong type, a non-finite number or one beyond +-1e4 (m or rad), a
// non-positive size, a distance-field resolution outside [0.001, 10] m or a max_distance beyond
// 10 m, a joint value outside the limits, a goal whose stated tool position disagrees with
// forward kinematics by more than 0.01 m, a robot that cannot be loaded (LoadRobotDescription's
// reasons, under "/robot"), a robot file outside the robot search path, or an octree file that
// is not a relative path inside the scene file's directory (common::ResolveConfined) or is not
// there.
[[nodiscard]] Scene LoadScene(const std::string& path, const RobotLoadOptions& robots = {},
                              const std::string& source = "");

// As LoadScene for JSON text; `source` names it in messages and octree files resolve inside
// `base_dir` ("" = none may be used), which messages call `base_label`.
[[nodiscard]] Scene ParseScene(const std::string& json_text, const std::string& source,
                               const std::string& base_dir = ".",
                               const RobotLoadOptions& robots = {},
                               const std::string& base_label = "the scene's directory");

// The robot model the scene mounts.
[[nodiscard]] RobotModel MakeRobotModel(const Scene& scene);

// The signed distance field of the scene's static obstacles over the scene's distance-field box,
// or, when the file gives none, the robot's reach box intersected with the workspace, sampled
// and bounded by scene.distance_field. Throws as BuildSignedDistanceField (`cancel` may be null).
[[nodiscard]] SignedDistanceField BuildSceneDistanceField(
    const Scene& scene, const RobotModel& robot, const std::atomic<bool>* cancel = nullptr);

}  // namespace foresight::planning
