#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace foresight::motion {

// The named 3D keypoints a body tracker reports, and which landmark of the human model
// (HumanModel::LandmarkNames()) each one stands for. A joint without a landmark is known (a pose
// may carry it) but left out of the fit: the model has no such point (legs, face, fingers) or
// moves it on its own (the left arm rests on the torso, the head turns with it).
struct JointSet {
  struct Joint {
    std::string name;      // as the tracker names it, e.g. "SHOULDER_RIGHT"
    std::string landmark;  // HumanModel landmark, empty = not fitted
    double weight = 1.0;   // multiplies the keypoint's confidence in the fit, (0, 100]
  };
  std::string name;  // e.g. "azure_kinect"
  std::vector<Joint> joints;

  // Index of the joint called `joint` (exact, case-sensitive), or -1.
  [[nodiscard]] int Find(std::string_view joint) const;
  // Number of joints with a landmark.
  [[nodiscard]] int fitted_joints() const;
};

// Limits a joint set must stay within.
inline constexpr int kMaxJointSetJoints = 128;
inline constexpr int kMaxJointNameLength = 64;

// Throws std::invalid_argument, naming the field ("joints[3].landmark"), for an empty or too long
// set name (1..64 characters of [A-Za-z0-9_.-]), no joint or more than kMaxJointSetJoints, an
// empty, too long or repeated joint name, an unknown landmark, a weight
// outside (0, 100], or no joint with a landmark.
void ValidateJointSet(const JointSet& set);

// Azure Kinect Body Tracking's 32 joints (k4abt_joint_id_t order, names without the K4ABT_JOINT_
// prefix: "PELVIS", "SPINE_NAVEL", ..., "EAR_RIGHT").
[[nodiscard]] const JointSet& AzureKinectJointSet();
// OpenPose BODY_25 (3D), 25 keypoints in OpenPose's order ("Nose", "Neck", "RShoulder", ...).
[[nodiscard]] const JointSet& Body25JointSet();
// The built-in set called `name` ("azure_kinect", "body_25"), or nullptr.
[[nodiscard]] const JointSet* BuiltinJointSet(std::string_view name);
[[nodiscard]] std::vector<std::string> BuiltinJointSetNames();

// Reads a joint-map file (JSON):
//   {"name": "lab_mocap",
//    "joints": [{"name": "RSHO", "landmark": "right_shoulder"},
//               {"name": "RELB", "landmark": "right_elbow", "weight": 0.5},
//               {"name": "LELB"}]}
// `landmark` absent or null: the joint is known but not fitted; `weight` defaults to 1. Throws
// std::invalid_argument starting with `source` for malformed JSON (with the byte offset), a wrong
// type or an unknown key (naming the field), or anything ValidateJointSet refuses.
[[nodiscard]] JointSet ParseJointMap(const std::string& text, const std::string& source);
// ParseJointMap of a file's contents; throws std::invalid_argument naming the path when it cannot
// be read or is larger than 1 MiB.
[[nodiscard]] JointSet LoadJointMapFile(const std::string& path);
// The JSON text ParseJointMap reads back to `set`.
[[nodiscard]] std::string JointMapJson(const JointSet& set);

// Keypoints of one frame in a joint set's order: cols of p = the set's joints (m, in the frame of
// the poses), confidence in [0, 1] per joint, 0 = occluded or not reported.
struct KeypointFrame {
  Eigen::Matrix3Xd p;
  Eigen::VectorXd confidence;
};

// Bound on a keypoint coordinate, m: a tracker at a table reports metres, and the bound keeps
// every squared residual finite.
inline constexpr double kMaxKeypointCoordinate = 1000.0;

// One keypoint as a client sends it.
struct NamedKeypoint {
  std::string name;
  Eigen::Vector3d p = Eigen::Vector3d::Zero();  // m
  double confidence = 1.0;                      // [0, 1]
};

// What is wrong with keypoint `index` of a pose: `field` is "name", "position" or "confidence".
struct KeypointProblem {
  int index = 0;
  std::string field;
  std::string message;
};

// The first problem of `keypoints` against `set`: an unknown joint name, a joint twice, a
// non-finite position or one beyond kMaxKeypointCoordinate, a confidence outside [0, 1] or not a
// number; nullopt when they are fine. More keypoints than the set has joints cannot be fine.
[[nodiscard]] std::optional<KeypointProblem> CheckKeypoints(
    const JointSet& set, const std::vector<NamedKeypoint>& keypoints);

// The frame of `keypoints` (joints the pose does not carry get confidence 0). Throws
// std::invalid_argument with "keypoints[i].field: message" for what CheckKeypoints reports.
[[nodiscard]] KeypointFrame ToKeypointFrame(const JointSet& set,
                                            const std::vector<NamedKeypoint>& keypoints);

}  // namespace foresight::motion
