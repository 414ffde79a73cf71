#include "core/motion/joint_set.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <stdexcept>

#include "core/common/strict_json.h"
#include "core/motion/human_model.h"

namespace foresight::motion {
namespace {

using nlohmann::json;

constexpr std::size_t kMaxJointMapBytes = 1 << 20;
constexpr double kMaxJointWeight = 100.0;

[[noreturn]] void Invalid(const std::string& what) { throw std::invalid_argument(what); }

bool ValidSetName(const std::string& name) {
  return !name.empty() && name.size() <= static_cast<std::size_t>(kMaxJointNameLength) &&
         std::all_of(name.begin(), name.end(), [](char c) {
           return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                  c == '_' || c == '.' || c == '-';
         });
}

JointSet Built(std::string name, std::vector<JointSet::Joint> joints) {
  JointSet set;
  set.name = std::move(name);
  set.joints = std::move(joints);
  ValidateJointSet(set);
  return set;
}

}  // namespace

int JointSet::Find(std::string_view joint) const {
  for (std::size_t i = 0; i < joints.size(); ++i) {
    if (joints[i].name == joint) return static_cast<int>(i);
  }
  return -1;
}

int JointSet::fitted_joints() const {
  return static_cast<int>(std::count_if(joints.begin(), joints.end(),
                                        [](const Joint& j) { return !j.landmark.empty(); }));
}

void ValidateJointSet(const JointSet& set) {
  if (!ValidSetName(set.name)) {
    Invalid("joint set name '" + set.name + "' must be 1-" + std::to_string(kMaxJointNameLength) +
            " characters of A-Z, a-z, 0-9, '_', '.', '-'");
  }
  const std::string where = "joint set '" + set.name + "': ";
  if (set.joints.empty() || set.joints.size() > static_cast<std::size_t>(kMaxJointSetJoints)) {
    Invalid(where + "joints: " + std::to_string(set.joints.size()) + " joints, expected 1-" +
            std::to_string(kMaxJointSetJoints));
  }
  std::set<std::string> names;
  for (std::size_t i = 0; i < set.joints.size(); ++i) {
    const JointSet::Joint& j = set.joints[i];
    const std::string field = where + "joints[" + std::to_string(i) + "].";
    if (j.name.empty() || j.name.size() > static_cast<std::size_t>(kMaxJointNameLength)) {
      Invalid(field + "name: must be 1-" + std::to_string(kMaxJointNameLength) + " characters");
    }
    if (!names.insert(j.name).second) Invalid(field + "name: joint '" + j.name + "' repeated");
    if (!j.landmark.empty() && HumanModel::LandmarkIndex(j.landmark) < 0) {
      std::string known;
      for (const std::string& n : HumanModel::LandmarkNames()) {
        known += (known.empty() ? "" : ", ") + n;
      }
      std::string message = field;
      message += "landmark: the human model has no landmark '";
      message += j.landmark;
      message += "' (known: ";
      message += known;
      message += ")";
      Invalid(message);
    }
    if (!(j.weight > 0.0 && j.weight <= kMaxJointWeight)) {
      std::ostringstream msg;
      msg << field << "weight: " << j.weight << " outside (0, " << kMaxJointWeight << "]";
      Invalid(msg.str());
    }
  }
  if (set.fitted_joints() == 0) Invalid(where + "joints: no joint names a landmark");
}

const JointSet& AzureKinectJointSet() {
  // k4abt_joint_id_t order. The left arm, the legs, the head and the face are not fitted: the
  // model's left arm rests on the torso and its head turns with it, and it has no legs.
  static const JointSet kSet = Built("azure_kinect", {{"PELVIS", "mid_hip"},
                                                      {"SPINE_NAVEL", "lumbar"},
                                                      {"SPINE_CHEST", "chest"},
                                                      {"NECK", "neck"},
                                                      {"CLAVICLE_LEFT", "left_clavicle"},
                                                      {"SHOULDER_LEFT", "left_shoulder"},
                                                      {"ELBOW_LEFT", ""},
                                                      {"WRIST_LEFT", ""},
                                                      {"HAND_LEFT", ""},
                                                      {"HANDTIP_LEFT", ""},
                                                      {"THUMB_LEFT", ""},
                                                      {"CLAVICLE_RIGHT", "right_clavicle"},
                                                      {"SHOULDER_RIGHT", "right_shoulder"},
                                                      {"ELBOW_RIGHT", "right_elbow"},
                                                      {"WRIST_RIGHT", "right_wrist"},
                                                      {"HAND_RIGHT", "right_palm"},
                                                      {"HANDTIP_RIGHT", "right_hand"},
                                                      {"THUMB_RIGHT", ""},
                                                      {"HIP_LEFT", "left_hip"},
                                                      {"KNEE_LEFT", ""},
                                                      {"ANKLE_LEFT", ""},
                                                      {"FOOT_LEFT", ""},
                                                      {"HIP_RIGHT", "right_hip"},
                                                      {"KNEE_RIGHT", ""},
                                                      {"ANKLE_RIGHT", ""},
                                                      {"FOOT_RIGHT", ""},
                                                      {"HEAD", ""},
                                                      {"NOSE", ""},
                                                      {"EYE_LEFT", ""},
                                                      {"EAR_LEFT", ""},
                                                      {"EYE_RIGHT", ""},
                                                      {"EAR_RIGHT", ""}});
  return kSet;
}

const JointSet& Body25JointSet() {
  // OpenPose's order. Its "Neck" is the middle of the shoulders.
  static const JointSet kSet = Built("body_25", {{"Nose", ""},
                                                 {"Neck", "neck_base"},
                                                 {"RShoulder", "right_shoulder"},
                                                 {"RElbow", "right_elbow"},
                                                 {"RWrist", "right_wrist"},
                                                 {"LShoulder", "left_shoulder"},
                                                 {"LElbow", ""},
                                                 {"LWrist", ""},
                                                 {"MidHip", "mid_hip"},
                                                 {"RHip", "right_hip"},
                                                 {"RKnee", ""},
                                                 {"RAnkle", ""},
                                                 {"LHip", "left_hip"},
                                                 {"LKnee", ""},
                                                 {"LAnkle", ""},
                                                 {"REye", ""},
                                                 {"LEye", ""},
                                                 {"REar", ""},
                                                 {"LEar", ""},
                                                 {"LBigToe", ""},
                                                 {"LSmallToe", ""},
                                                 {"LHeel", ""},
                                                 {"RBigToe", ""},
                                                 {"RSmallToe", ""},
                                                 {"RHeel", ""}});
  return kSet;
}

const JointSet* BuiltinJointSet(std::string_view name) {
  if (name == AzureKinectJointSet().name) return &AzureKinectJointSet();
  if (name == Body25JointSet().name) return &Body25JointSet();
  return nullptr;
}

std::vector<std::string> BuiltinJointSetNames() {
  return {AzureKinectJointSet().name, Body25JointSet().name};
}

JointSet ParseJointMap(const std::string& text, const std::string& source) {
  const json root = ParseStrictJson(text, source);
  auto fail = [&source](const std::string& field, const std::string& what) {
    Invalid(source + ": " + field + ": " + what);
  };
  if (!root.is_object()) fail("(root)", "expected an object with \"name\" and \"joints\"");
  for (const auto& [key, value] : root.items()) {
    if (key != "name" && key != "joints" && key != "description") {
      fail(key, "unknown key (expected name, joints, description)");
    }
  }
  JointSet set;
  if (!root.contains("name") || !root["name"].is_string()) fail("name", "a string is required");
  set.name = root["name"].get<std::string>();
  if (root.contains("description") && !root["description"].is_string()) {
    fail("description", "must be a string");
  }
  if (!root.contains("joints") || !root["joints"].is_array()) {
    fail("joints", "an array of {\"name\", \"landmark\", \"weight\"} objects is required");
  }
  const json& joints = root["joints"];
  if (joints.size() > static_cast<std::size_t>(kMaxJointSetJoints)) {
    fail("joints",
         std::to_string(joints.size()) + " joints, at most " + std::to_string(kMaxJointSetJoints));
  }
  for (std::size_t i = 0; i < joints.size(); ++i) {
    const json& j = joints[i];
    const std::string field = "joints[" + std::to_string(i) + "]";
    if (!j.is_object()) fail(field, "expected an object");
    for (const auto& [key, value] : j.items()) {
      if (key != "name" && key != "landmark" && key != "weight") {
        std::string path = field;
        path += '.';
        path += key;
        fail(path, "unknown key (expected name, landmark, weight)");
      }
    }
    JointSet::Joint joint;
    if (!j.contains("name") || !j["name"].is_string()) {
      fail(field + ".name", "a string is required");
    }
    joint.name = j["name"].get<std::string>();
    if (j.contains("landmark") && !j["landmark"].is_null()) {
      if (!j["landmark"].is_string()) fail(field + ".landmark", "must be a string or null");
      joint.landmark = j["landmark"].get<std::string>();
      if (joint.landmark.empty()) fail(field + ".landmark", "empty (use null for not fitted)");
    }
    if (j.contains("weight")) {
      if (!j["weight"].is_number()) fail(field + ".weight", "must be a number");
      joint.weight = j["weight"].get<double>();
    }
    set.joints.push_back(std::move(joint));
  }
  try {
    ValidateJointSet(set);
  } catch (const std::invalid_argument& e) {
    Invalid(source + ": " + e.what());
  }
  return set;
}

JointSet LoadJointMapFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) Invalid(path + ": cannot open the joint-map file");
  std::string text;
  char buffer[4096];
  while (in.read(buffer, sizeof buffer) || in.gcount() > 0) {
    text.append(buffer, static_cast<std::size_t>(in.gcount()));
    if (text.size() > kMaxJointMapBytes) {
      Invalid(path + ": joint-map file larger than " + std::to_string(kMaxJointMapBytes) +
              " bytes");
    }
  }
  if (in.bad()) Invalid(path + ": cannot read the joint-map file");
  return ParseJointMap(text, path);
}

std::string JointMapJson(const JointSet& set) {
  json joints = json::array();
  for (const JointSet::Joint& j : set.joints) {
    json o = {{"name", j.name}};
    o["landmark"] = j.landmark.empty() ? json(nullptr) : json(j.landmark);
    if (j.weight != 1.0) o["weight"] = j.weight;
    joints.push_back(std::move(o));
  }
  return json({{"name", set.name}, {"joints", joints}}).dump(2) + "\n";
}

std::optional<KeypointProblem> CheckKeypoints(const JointSet& set,
                                              const std::vector<NamedKeypoint>& keypoints) {
  std::vector<int> seen_at(set.joints.size(), -1);
  for (std::size_t i = 0; i < keypoints.size(); ++i) {
    const NamedKeypoint& k = keypoints[i];
    const int index = static_cast<int>(i);
    const int joint = set.Find(k.name);
    if (joint < 0) {
      return KeypointProblem{
          index, "name",
          "unknown joint '" + k.name.substr(0, kMaxJointNameLength) + "' in joint set " + set.name};
    }
    if (seen_at[static_cast<std::size_t>(joint)] >= 0) {
      return KeypointProblem{index, "name",
                             "joint '" + k.name + "' given twice (first at keypoints[" +
                                 std::to_string(seen_at[static_cast<std::size_t>(joint)]) + "])"};
    }
    seen_at[static_cast<std::size_t>(joint)] = index;
    for (int c = 0; c < 3; ++c) {
      if (!std::isfinite(k.p(c)) || std::abs(k.p(c)) > kMaxKeypointCoordinate) {
        std::ostringstream msg;
        msg << "joint '" << k.name << "' coordinate "
            << "xyz"[c] << " = " << k.p(c) << " must be finite and within +-"
            << kMaxKeypointCoordinate << " m";
        return KeypointProblem{index, "position", msg.str()};
      }
    }
    if (!(k.confidence >= 0.0 && k.confidence <= 1.0)) {
      std::ostringstream msg;
      msg << "joint '" << k.name << "' confidence " << k.confidence << " outside [0, 1]";
      return KeypointProblem{index, "confidence", msg.str()};
    }
  }
  return std::nullopt;
}

KeypointFrame ToKeypointFrame(const JointSet& set, const std::vector<NamedKeypoint>& keypoints) {
  if (const std::optional<KeypointProblem> problem = CheckKeypoints(set, keypoints)) {
    Invalid("keypoints[" + std::to_string(problem->index) + "]." + problem->field + ": " +
            problem->message);
  }
  const Eigen::Index n = static_cast<Eigen::Index>(set.joints.size());
  KeypointFrame frame{Eigen::Matrix3Xd::Zero(3, n), Eigen::VectorXd::Zero(n)};
  for (const NamedKeypoint& k : keypoints) {
    const int joint = set.Find(k.name);
    frame.p.col(joint) = k.p;
    frame.confidence(joint) = k.confidence;
  }
  return frame;
}

}  // namespace foresight::motion
