#include "core/motion/joint_set.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <set>
#include <stdexcept>
#include <string>

#include "core/motion/human_model.h"
#include "tests/testing/temp_dir.h"

namespace foresight::motion {
namespace {

using ::testing::HasSubstr;

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(JointSetTest, AzureKinectHasItsThirtyTwoJointsInSdkOrder) {
  const JointSet& set = AzureKinectJointSet();
  EXPECT_EQ(set.name, "azure_kinect");
  ASSERT_EQ(set.joints.size(), 32u);
  EXPECT_EQ(set.joints[0].name, "PELVIS");
  EXPECT_EQ(set.joints[1].name, "SPINE_NAVEL");
  EXPECT_EQ(set.joints[14].name, "WRIST_RIGHT");
  EXPECT_EQ(set.joints[26].name, "HEAD");
  EXPECT_EQ(set.joints[31].name, "EAR_RIGHT");
  EXPECT_EQ(set.Find("HANDTIP_RIGHT"), 16);
  EXPECT_EQ(set.joints[16].landmark, "right_hand");
  EXPECT_EQ(set.Find("handtip_right"), -1);  // names are exact
  // The moving right arm and the trunk are fitted; the left arm (at rest in the model) is not.
  EXPECT_EQ(set.joints[static_cast<std::size_t>(set.Find("ELBOW_RIGHT"))].landmark, "right_elbow");
  EXPECT_EQ(set.joints[static_cast<std::size_t>(set.Find("ELBOW_LEFT"))].landmark, "");
  EXPECT_EQ(set.fitted_joints(), 14);
  EXPECT_NO_THROW(ValidateJointSet(set));
}

TEST(JointSetTest, Body25HasItsTwentyFiveKeypointsInOpenPoseOrder) {
  const JointSet& set = Body25JointSet();
  EXPECT_EQ(set.name, "body_25");
  ASSERT_EQ(set.joints.size(), 25u);
  EXPECT_EQ(set.joints[0].name, "Nose");
  EXPECT_EQ(set.joints[4].name, "RWrist");
  EXPECT_EQ(set.joints[8].name, "MidHip");
  EXPECT_EQ(set.joints[24].name, "RHeel");
  EXPECT_EQ(set.fitted_joints(), 8);
  EXPECT_EQ(BuiltinJointSet("body_25"), &set);
  EXPECT_EQ(BuiltinJointSet("azure_kinect"), &AzureKinectJointSet());
  EXPECT_EQ(BuiltinJointSet("kinect_v2"), nullptr);
  EXPECT_THAT(BuiltinJointSetNames(), ::testing::ElementsAre("azure_kinect", "body_25"));
}

TEST(JointSetTest, JointMapFilesRoundTrip) {
  const std::string text = R"({
    "name": "lab_mocap",
    "description": "four markers",
    "joints": [
      {"name": "RSHO", "landmark": "right_shoulder"},
      {"name": "RELB", "landmark": "right_elbow", "weight": 0.5},
      {"name": "RWRA", "landmark": "right_wrist"},
      {"name": "LELB", "landmark": null},
      {"name": "LWRA"}
    ]})";
  const JointSet set = ParseJointMap(text, "lab.json");
  EXPECT_EQ(set.name, "lab_mocap");
  ASSERT_EQ(set.joints.size(), 5u);
  EXPECT_EQ(set.joints[1].landmark, "right_elbow");
  EXPECT_DOUBLE_EQ(set.joints[1].weight, 0.5);
  EXPECT_DOUBLE_EQ(set.joints[0].weight, 1.0);
  EXPECT_EQ(set.joints[3].landmark, "");
  EXPECT_EQ(set.joints[4].landmark, "");
  EXPECT_EQ(set.fitted_joints(), 3);

  const JointSet again = ParseJointMap(JointMapJson(set), "again");
  ASSERT_EQ(again.joints.size(), set.joints.size());
  for (std::size_t i = 0; i < set.joints.size(); ++i) {
    EXPECT_EQ(again.joints[i].name, set.joints[i].name);
    EXPECT_EQ(again.joints[i].landmark, set.joints[i].landmark);
    EXPECT_EQ(again.joints[i].weight, set.joints[i].weight);
  }
  // The built-in sets written out read back as themselves.
  const JointSet azure = ParseJointMap(JointMapJson(AzureKinectJointSet()), "azure");
  EXPECT_EQ(azure.fitted_joints(), 14);

  testing::TempDir dir;
  const std::string path = dir.path() + "/lab.json";
  std::ofstream(path) << text;
  EXPECT_EQ(LoadJointMapFile(path).joints.size(), 5u);
  EXPECT_THAT(ErrorOf([&] { (void)LoadJointMapFile(dir.path() + "/missing.json"); }),
              HasSubstr("cannot open"));
}

TEST(JointSetTest, MalformedJointMapsNameTheField) {
  struct Case {
    const char* text;
    const char* expected;
  };
  const Case cases[] = {
      {"{\"name\": \"x\", \"joints\": [", "invalid JSON"},
      {"[1, 2]", "(root)"},
      {R"({"joints": [{"name": "A", "landmark": "pelvis"}]})", "name: a string is required"},
      {R"({"name": "x y", "joints": [{"name": "A", "landmark": "pelvis"}]})", "joint set name"},
      {R"({"name": "x", "joints": {}})", "joints: an array"},
      {R"({"name": "x", "joints": []})", "joints: 0 joints"},
      {R"({"name": "x", "joints": [{"name": "A", "landmark": "pelvis"}], "extra": 1})",
       "extra: unknown key"},
      {R"({"name": "x", "joints": [{"name": "A", "landmark": "pelvis", "offset": 1}]})",
       "joints[0].offset: unknown key"},
      {R"({"name": "x", "joints": [{"landmark": "pelvis"}]})", "joints[0].name"},
      {R"({"name": "x", "joints": [{"name": "A", "landmark": "left_knee"}]})",
       "joints[0].landmark: the human model has no landmark 'left_knee'"},
      {R"({"name": "x", "joints": [{"name": "A", "landmark": 3}]})", "joints[0].landmark"},
      {R"({"name": "x", "joints": [{"name": "A", "landmark": ""}]})", "joints[0].landmark"},
      {R"({"name": "x", "joints": [{"name": "A", "landmark": "pelvis"},
                                   {"name": "A", "landmark": "lumbar"}]})",
       "joints[1].name: joint 'A' repeated"},
      {R"({"name": "x", "joints": [{"name": "A", "landmark": "pelvis", "weight": 0}]})",
       "joints[0].weight"},
      {R"({"name": "x", "joints": [{"name": "A", "landmark": "pelvis", "weight": "1"}]})",
       "joints[0].weight: must be a number"},
      {R"({"name": "x", "joints": [{"name": "A"}]})", "no joint names a landmark"},
      {R"({"name": "x", "name": "y", "joints": [{"name": "A", "landmark": "pelvis"}]})",
       "duplicate key 'name'"},
  };
  for (const Case& c : cases) {
    const std::string error = ErrorOf([&] { (void)ParseJointMap(c.text, "map.json"); });
    EXPECT_THAT(error, HasSubstr(c.expected)) << c.text;
    EXPECT_THAT(error, HasSubstr("map.json")) << c.text;
  }
}

TEST(JointSetTest, KeypointsAreCheckedAgainstTheSet) {
  const JointSet& set = AzureKinectJointSet();
  std::vector<NamedKeypoint> keypoints = {{"PELVIS", Eigen::Vector3d(0.1, 0.2, 0.9), 0.9},
                                          {"WRIST_RIGHT", Eigen::Vector3d(0.3, -0.2, 1.0), 0.5}};
  EXPECT_FALSE(CheckKeypoints(set, keypoints).has_value());
  const KeypointFrame frame = ToKeypointFrame(set, keypoints);
  ASSERT_EQ(frame.p.cols(), 32);
  EXPECT_EQ(frame.p.col(14), Eigen::Vector3d(0.3, -0.2, 1.0));
  EXPECT_DOUBLE_EQ(frame.confidence(14), 0.5);
  EXPECT_DOUBLE_EQ(frame.confidence(13), 0.0);  // not sent: missing

  struct Case {
    NamedKeypoint extra;
    const char* field;
    const char* message;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const Case cases[] = {
      {{"WRIST", Eigen::Vector3d::Zero(), 1.0}, "name", "unknown joint 'WRIST'"},
      {{"PELVIS", Eigen::Vector3d::Zero(), 1.0}, "name", "given twice (first at keypoints[0])"},
      {{"HEAD", Eigen::Vector3d(0, nan, 0), 1.0}, "position", "coordinate y"},
      {{"HEAD", Eigen::Vector3d(inf, 0, 0), 1.0}, "position", "coordinate x"},
      {{"HEAD", Eigen::Vector3d(0, 0, 2000.0), 1.0}, "position", "within +-1000"},
      {{"HEAD", Eigen::Vector3d::Zero(), 1.5}, "confidence", "outside [0, 1]"},
      {{"HEAD", Eigen::Vector3d::Zero(), -0.1}, "confidence", "outside [0, 1]"},
      {{"HEAD", Eigen::Vector3d::Zero(), nan}, "confidence", "outside [0, 1]"},
  };
  for (const Case& c : cases) {
    std::vector<NamedKeypoint> bad = keypoints;
    bad.push_back(c.extra);
    const std::optional<KeypointProblem> problem = CheckKeypoints(set, bad);
    ASSERT_TRUE(problem.has_value()) << c.message;
    EXPECT_EQ(problem->index, 2);
    EXPECT_EQ(problem->field, c.field);
    EXPECT_THAT(problem->message, HasSubstr(c.message));
    EXPECT_THAT(ErrorOf([&] { (void)ToKeypointFrame(set, bad); }),
                HasSubstr(std::string("keypoints[2].") + c.field));
  }
}

TEST(JointSetTest, EveryLandmarkOfTheBuiltInSetsExists) {
  const HumanModel model;
  for (const std::string& name : BuiltinJointSetNames()) {
    std::set<std::string> landmarks;
    for (const JointSet::Joint& j : BuiltinJointSet(name)->joints) {
      if (j.landmark.empty()) continue;
      EXPECT_NO_THROW((void)model.Landmark(j.landmark)) << name << " " << j.name;
      EXPECT_TRUE(landmarks.insert(j.landmark).second)
          << name << " maps two joints to " << j.landmark;
    }
  }
}

}  // namespace
}  // namespace foresight::motion
