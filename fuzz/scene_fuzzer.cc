// Fuzz target: the scene JSON (planning::ParseScene, as a session's inline scene_json) and, for
// a scene that parses, the robot model it places. Every input must parse or be refused with
// std::invalid_argument; octree paths resolve inside an empty scratch directory.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "core/planning/scene.h"
#include "fuzz/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string base = [] {
    const std::string marker = foresight::fuzz::WriteScratchFile("scene-base", nullptr, 0);
    return marker.substr(0, marker.rfind('/'));
  }();
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const foresight::planning::Scene scene =
        foresight::planning::ParseScene(text, "fuzz.json", base);
    (void)foresight::planning::MakeRobotModel(scene);
  } catch (const std::invalid_argument&) {
    // Refused: the expected outcome of most inputs.
  }
  return 0;
}
