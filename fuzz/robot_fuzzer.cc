// Fuzz target: a robot sent inline (planning::LoadRobotDescription of a URDF text and a robot
// description JSON, as a session's inline scene carries them) and, for one that loads, its
// forward kinematics. The input is the URDF, then optionally a line "----" and the description;
// the chain runs from link "base" to link "tool". Every input must load or be refused with
// std::invalid_argument, and an inline URDF reads no file.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>

#include "core/planning/robot_description.h"
#include "core/planning/robot_model.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  foresight::planning::RobotSource source;
  const size_t split = text.find("\n----\n");
  source.urdf_text = text.substr(0, split);
  if (split != std::string::npos) {
    source.description_text = text.substr(split + 6);
    source.description_name = "fuzz.json";
  }
  source.base_link = "base";
  source.tip_link = "tool";
  try {
    auto description = std::make_shared<const foresight::planning::RobotDescription>(
        foresight::planning::LoadRobotDescription(source, {}));
    const foresight::planning::RobotModel robot(description, Eigen::Isometry3d::Identity());
    (void)robot.TipPose(Eigen::VectorXd::Zero(robot.dof()));
  } catch (const std::invalid_argument&) {
    // Refused: the expected outcome of most inputs.
  }
  return 0;
}
