// Fuzz target: the body-tracker input parsers (core/motion/joint_set.h, library.h). The first
// byte picks the input: bit 0 clear, a joint-map file (ParseJointMap), which must also read back
// from its own JointMapJson to the same set, and whose set must fit the rest posture's keypoints
// without throwing; bit 0 set, a keypoint recording (LoadKeypointFile, the joint set recognised
// from its columns), which is then fitted frame by frame. Every input must either be read or be
// refused with std::invalid_argument.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>

#include "core/motion/human_model.h"
#include "core/motion/joint_set.h"
#include "core/motion/keypoint_fit.h"
#include "core/motion/library.h"
#include "fuzz/fuzz_input.h"

namespace {

using foresight::motion::JointSet;

[[noreturn]] void Fail(const char* what) {
  std::fprintf(stderr, "keypoints_fuzzer: %s\n", what);
  std::abort();
}

void SameSet(const JointSet& a, const JointSet& b) {
  if (a.name != b.name || a.joints.size() != b.joints.size()) Fail("round trip changed the set");
  for (std::size_t i = 0; i < a.joints.size(); ++i) {
    const JointSet::Joint& x = a.joints[i];
    const JointSet::Joint& y = b.joints[i];
    if (x.name != y.name || x.landmark != y.landmark || x.weight != y.weight) {
      Fail("round trip changed a joint");
    }
  }
}

void JointMap(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  JointSet set;
  try {
    set = foresight::motion::ParseJointMap(text, "fuzz.json");
  } catch (const std::invalid_argument&) {
    return;  // a refused file: the expected outcome of most inputs
  }
  // A set that was read is valid: it writes and reads back unchanged, and it can be fitted.
  JointSet back;
  try {
    back = foresight::motion::ParseJointMap(foresight::motion::JointMapJson(set), "round trip");
  } catch (const std::invalid_argument&) {
    Fail("a set that was read does not read back from its own JSON");
  }
  SameSet(set, back);
  const foresight::motion::HumanModel model;
  const Eigen::VectorXd rest = Eigen::VectorXd::Zero(foresight::motion::kHumanDof);
  foresight::motion::KeypointFitter fitter(model, set, {}, 1.0);
  (void)fitter.Fit(0.0, foresight::motion::RenderKeypoints(model, set, rest, 1.1));
  (void)fitter.Fit(1.0 / 30.0, foresight::motion::RenderKeypoints(model, set, rest, 1.1));
}

void Recording(const uint8_t* data, size_t size) {
  const std::string path = foresight::fuzz::WriteScratchFile("keypoints.csv", data, size);
  try {
    const foresight::motion::KeypointRecording recording =
        foresight::motion::LoadKeypointFile(path);
    const foresight::motion::HumanModel model;
    (void)foresight::motion::FitKeypointRecording(recording, model, {});
  } catch (const std::invalid_argument&) {
    // A refused file, or one of which fewer than 2 frames fit.
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  if ((data[0] & 1) == 0) {
    JointMap(data + 1, size - 1);
  } else {
    Recording(data + 1, size - 1);
  }
  return 0;
}
