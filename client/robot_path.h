#pragma once

#include <CLI/CLI.hpp>
#include <string>

#include "core/planning/robot_description.h"
#include "core/planning/scene.h"

namespace foresight::client {

// Adds --robot-path DIR[:DIR] to `cmd`: where `package://NAME/...` robot files are found.
inline void AddRobotPathOption(CLI::App* cmd, std::string* value) {
  cmd->add_option("--robot-path", *value,
                  "Robot search path, DIR[:DIR...]: package://NAME/... names DIR/NAME/... in the "
                  "first DIR that holds it (the ROS_PACKAGE_PATH rule); searched before "
                  "$FORESIGHT_ROBOT_PATH and the robots this build ships");
}

// The search path of --robot-path's entries, then the default one (planning::
// DefaultRobotSearchPath: $FORESIGHT_ROBOT_PATH, this source tree's robots/, the installed ones).
inline planning::RobotLoadOptions RobotLoading(const std::string& robot_path) {
  planning::RobotLoadOptions options;
  planning::RobotSearchPath path = planning::RobotSearchPath::Parse(robot_path);
  for (const auto& dir : options.search_path.dirs) path.dirs.push_back(dir);
  options.search_path = std::move(path);
  return options;
}

}  // namespace foresight::client
