#pragma once

#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include "core/planning/robot_description.h"
#include "core/planning/robot_model.h"

namespace foresight::testing {

// The robots this repository ships (robots/).
inline std::string RepositoryRobotsDir() { return std::string(FORESIGHT_SOURCE_DIR) + "/robots"; }

// The robot descriptions of other projects beside the repository (FORESIGHT_SHARED_ROBOTS_DIR:
// Panda, UR3e, iiwa14, PR2), or "" when absent.
inline std::string SharedRobotsDir() {
  const std::string p = FORESIGHT_SHARED_ROBOTS_DIR;
  return std::filesystem::is_directory(p) ? p : std::string();
}

// The search path of the tests: the repository's robots/, then the shared ones.
inline planning::RobotSearchPath TestRobotPath() {
  planning::RobotSearchPath path;
  path.dirs.emplace_back(RepositoryRobotsDir());
  if (!SharedRobotsDir().empty()) path.dirs.emplace_back(SharedRobotsDir());
  return path;
}

inline std::string ReadText(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path.string());
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Loads `urdf` (a package:// name) with its chain and optional description from the search path.
inline std::shared_ptr<const planning::RobotDescription> LoadRobot(
    const std::string& urdf, const std::string& base, const std::string& tip,
    const std::string& description = "", std::map<std::string, double> held = {},
    const planning::RobotDescriptionParams& params = {}) {
  const planning::RobotSearchPath path = TestRobotPath();
  planning::RobotSource source;
  source.urdf_file = planning::ResolveRobotFile(urdf, path, "", "URDF");
  source.urdf_text = ReadText(source.urdf_file->path);
  source.base_link = base;
  source.tip_link = tip;
  source.held_joints = std::move(held);
  if (!description.empty()) {
    const planning::RobotFile d = planning::ResolveRobotFile(description, path, "", "description");
    source.description_text = ReadText(d.path);
    source.description_name = d.display;
  }
  return std::make_shared<const planning::RobotDescription>(
      planning::LoadRobotDescription(source, path, params));
}

// The PR2 right arm as the repository's scenes use it: base_footprint -> r_gripper_tool_frame
// with the torso held at `torso` (m) and the SBPL spheres of robots/.
inline std::shared_ptr<const planning::RobotDescription> Pr2RightArm(double torso = 0.0) {
  return LoadRobot("package://drake_models/pr2_description/urdf/pr2_simplified.urdf",
                   "base_footprint", "r_gripper_tool_frame",
                   "package://drake_models/pr2_description/urdf/pr2_right_arm.json",
                   {{"torso_lift_joint", torso}});
}

// Planar mounting: position (x, y, z) and a heading about the world z axis.
inline Eigen::Isometry3d Mount(double x, double y, double yaw, double z = 0.0) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  X.translation() = Eigen::Vector3d(x, y, z);
  return X;
}

inline planning::RobotModel Pr2Model(double x = 0.0, double y = 0.0, double yaw = 0.0,
                                     double torso = 0.0) {
  return planning::RobotModel(Pr2RightArm(torso), Mount(x, y, yaw));
}

}  // namespace foresight::testing
