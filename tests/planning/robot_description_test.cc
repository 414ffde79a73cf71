#include "core/planning/robot_description.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "core/planning/robot_model.h"
#include "tests/testing/robots.h"
#include "tests/testing/temp_dir.h"

namespace foresight::planning {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

// A two-joint arm; `extra` goes inside <robot>, `mesh` (when given) is link b's collision.
std::string Arm(const std::string& joint1_origin = "0 0 0.1",
                const std::string& limits = "lower=\"-1\" upper=\"1\"",
                const std::string& mesh = "", const std::string& extra = "") {
  const std::string b_geometry =
      mesh.empty() ? "<box size=\"0.1 0.1 0.2\"/>" : "<mesh filename=\"" + mesh + "\"/>";
  return R"(<?xml version="1.0"?>
<robot name="arm" xmlns:drake="http://drake.mit.edu">
  <link name="base"/>
  <link name="a"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <link name="b"><collision><geometry>)" +
         b_geometry + R"(</geometry></collision></link>
  <link name="tool"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="a"/><origin xyz=")" +
         joint1_origin + R"("/>
    <axis xyz="0 0 1"/><limit )" +
         limits + R"( velocity="1.5" effort="10" drake:acceleration="7.5"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="a"/><child link="b"/><origin xyz="0 0 0.2"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2" effort="10"/>
  </joint>
  <joint name="flange" type="fixed"><parent link="b"/><child link="tool"/><origin xyz="0 0 0.3"/></joint>
  <gazebo reference="b"><material>Gazebo/Grey</material></gazebo>
  <transmission name="t"><type>SimpleTransmission</type><joint name="j1"/></transmission>
  <drake:collision_filter_group name="g"><drake:member link="a"/></drake:collision_filter_group>
)" + extra +
         "\n</robot>\n";
}

RobotSource Inline(const std::string& urdf, const std::string& base = "base",
                   const std::string& tip = "tool") {
  RobotSource s;
  s.urdf_text = urdf;
  s.base_link = base;
  s.tip_link = tip;
  return s;
}

// The message LoadRobotDescription throws, or "" when it loads.
std::string ErrorOf(const RobotSource& source, const RobotSearchPath& path = {},
                    const RobotDescriptionParams& params = {}) {
  try {
    (void)LoadRobotDescription(source, path, params);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(RobotDescriptionTest, LoadsAChainWithItsLimitsAndUnknownTags) {
  const RobotDescription d = LoadRobotDescription(Inline(Arm()), {});
  EXPECT_EQ(d.name, "arm");
  ASSERT_EQ(d.dof(), 2);
  EXPECT_EQ(d.joints[0].name, "j1");
  EXPECT_DOUBLE_EQ(d.joints[0].lower, -1.0);
  EXPECT_DOUBLE_EQ(d.joints[0].velocity, 1.5);
  EXPECT_DOUBLE_EQ(d.joints[0].acceleration, 7.5);  // drake:acceleration
  EXPECT_EQ(d.joints[0].acceleration_source, "urdf");
  EXPECT_DOUBLE_EQ(d.joints[1].acceleration, RobotDescriptionParams{}.default_acceleration);
  EXPECT_EQ(d.joints[1].acceleration_source, "default");
  EXPECT_EQ(d.tip_frame, 2);  // the fixed flange is folded into link b's frame
  EXPECT_TRUE(d.X_FTip.translation().isApprox(Eigen::Vector3d(0, 0, 0.3)));
  // The sphere is its own cover; the box gets a cover within the tolerance.
  ASSERT_EQ(d.covers.size(), 2u);
  EXPECT_EQ(d.covers[0].link, "a");
  EXPECT_EQ(d.covers[0].spheres, 1);
  EXPECT_EQ(d.covers[0].excess, 0.0);
  EXPECT_GT(d.covers[1].spheres, 1);
  EXPECT_LE(d.covers[1].excess, d.sphere_tolerance + 1e-12);
  EXPECT_FALSE(d.points.empty());
}

TEST(RobotDescriptionTest, TheDescriptionFileOverridesLimitsSpheresAndStaticChecks) {
  RobotSource s = Inline(Arm());
  s.description_text = R"({"format": "foresight-robot", "version": 1,
    "acceleration_limits": {"j2": 3.0}, "velocity_limits": {"j1": 0.5},
    "spheres": [{"link": "b", "name": "b0", "center": [0, 0, 0.1], "radius": 0.08}],
    "skip_static_links": ["a"],
    "interference_points": {"sphere_centres": false, "spacing": 0.1,
      "segments": [{"link": "b", "from": [0, 0, 0], "to": [0, 0, 0.3]}]}})";
  s.description_name = "arm.json";
  const RobotDescription d = LoadRobotDescription(s, {});
  EXPECT_DOUBLE_EQ(d.joints[1].acceleration, 3.0);
  EXPECT_EQ(d.joints[1].acceleration_source, "description");
  EXPECT_DOUBLE_EQ(d.joints[0].velocity, 0.5);
  EXPECT_EQ(d.joints[0].velocity_source, "description");
  ASSERT_EQ(d.spheres.size(), 2u);  // a's URDF sphere and b's listed one
  EXPECT_FALSE(d.spheres[0].check_static);
  EXPECT_EQ(d.spheres[1].name, "b0");
  EXPECT_TRUE(d.spheres[1].check_static);
  ASSERT_EQ(d.points.size(), 4u);  // 0, 0.1, 0.2, 0.3 along b
  // Unknown names in the description are refused, naming the file.
  s.description_text =
      R"({"format": "foresight-robot", "version": 1, "acceleration_limits": {"j9": 1}})";
  EXPECT_THAT(ErrorOf(s), AllOf(HasSubstr("arm.json"), HasSubstr("j9")));
  s.description_text =
      R"({"format": "foresight-robot", "version": 1, "spheres": [{"link": "c", "center": [0,0,0], "radius": 0.1}]})";
  EXPECT_THAT(ErrorOf(s), AllOf(HasSubstr("arm.json"), HasSubstr("unknown link 'c'")));
  s.description_text = R"({"format": "foresight-robot", "version": 1, "colour": 1})";
  EXPECT_THAT(ErrorOf(s), HasSubstr("/colour: unknown key"));
  s.description_text = R"({"format": "foresight-robot", "version": 1, )";
  EXPECT_THAT(ErrorOf(s), AllOf(HasSubstr("arm.json"), HasSubstr("invalid JSON")));
}

TEST(RobotDescriptionTest, HeldJointsAreFoldedAndMimicsFollowTheirLeader) {
  if (testing::SharedRobotsDir().empty() &&
      !std::filesystem::exists(testing::RepositoryRobotsDir())) {
    GTEST_SKIP();
  }
  // The PR2's fingers: the tips mimic the left finger joint, so opening it moves all four.
  const auto closed = testing::Pr2RightArm(0.1);
  const auto open = testing::LoadRobot(
      "package://drake_models/pr2_description/urdf/pr2_simplified.urdf", "base_footprint",
      "r_gripper_tool_frame", "package://drake_models/pr2_description/urdf/pr2_right_arm.json",
      {{"torso_lift_joint", 0.1}, {"r_gripper_l_finger_joint", 0.5}});
  EXPECT_DOUBLE_EQ(open->held_joints.at("r_gripper_r_finger_tip_joint"), 0.5);
  int moved = 0;
  for (size_t i = 0; i < closed->spheres.size(); ++i) {
    const bool finger = closed->spheres[i].link.find("finger") != std::string::npos;
    const bool differs = (closed->spheres[i].p_FC - open->spheres[i].p_FC).norm() > 1e-3;
    EXPECT_EQ(finger, differs) << closed->spheres[i].name;
    moved += differs ? 1 : 0;
  }
  EXPECT_EQ(moved, 8);
  // The torso height raises the whole arm.
  const RobotModel low(testing::Pr2RightArm(0.0), Eigen::Isometry3d::Identity());
  const RobotModel high(testing::Pr2RightArm(0.3), Eigen::Isometry3d::Identity());
  EXPECT_NEAR((high.TipPose(Eigen::VectorXd::Zero(7)).translation() -
               low.TipPose(Eigen::VectorXd::Zero(7)).translation())
                  .z(),
              0.3, 1e-12);
}

// ---- Bad input: every case of the loader's contract, each with a message naming the file -----

TEST(RobotDescriptionBadInputTest, MalformedXml) {
  EXPECT_THAT(ErrorOf(Inline("<robot name=\"x\"><link name=\"a\"></robot>")),
              AllOf(HasSubstr("inline URDF"), HasSubstr("malformed XML")));
  EXPECT_THAT(ErrorOf(Inline("<?xml version=\"1.0\"?><nothing/>")), HasSubstr("no <robot>"));
  // Well-formed XML that is not a valid URDF: urdfdom's own reason.
  EXPECT_THAT(ErrorOf(Inline("<robot name=\"x\"><joint name=\"j\" type=\"revolute\"/></robot>")),
              HasSubstr("cannot parse the URDF"));
}

TEST(RobotDescriptionBadInputTest, BaseAndTipNotConnectedOrUnknown) {
  EXPECT_THAT(ErrorOf(Inline(Arm(), "tool", "base")),
              HasSubstr("tip link 'base' is not below base link 'tool'"));
  EXPECT_THAT(ErrorOf(Inline(Arm(), "base", "hand")),
              AllOf(HasSubstr("tip link 'hand' is not a link"), HasSubstr("links: ")));
  EXPECT_THAT(ErrorOf(Inline(Arm(), "", "tool")), HasSubstr("base link ''"));
}

TEST(RobotDescriptionBadInputTest, AChainWithoutAMovableJoint) {
  EXPECT_THAT(ErrorOf(Inline(Arm(), "b", "tool")), HasSubstr("has no movable joint"));
  // Holding every joint of the chain leaves none either.
  RobotSource held = Inline(Arm());
  held.held_joints = {{"j1", 0.0}, {"j2", 0.0}};
  EXPECT_THAT(ErrorOf(held), HasSubstr("has no movable joint"));
}

TEST(RobotDescriptionBadInputTest, LowerAboveUpper) {
  EXPECT_THAT(ErrorOf(Inline(Arm("0 0 0.1", "lower=\"1\" upper=\"-1\""))),
              AllOf(HasSubstr("joint 'j1'"), HasSubstr("lower limit 1 is above upper limit -1")));
}

TEST(RobotDescriptionBadInputTest, NaNOrHugeNumbersInAnOrigin) {
  for (const std::string origin : {"0 nan 0.1", "0 0 1e400", "0 0 5e3"}) {
    const std::string error = ErrorOf(Inline(Arm(origin)));
    EXPECT_THAT(error, HasSubstr("inline URDF")) << origin;
    EXPECT_FALSE(error.empty()) << origin;
  }
  EXPECT_THAT(ErrorOf(Inline(Arm("0 0 5e3"))), HasSubstr("out-of-range"));
}

TEST(RobotDescriptionBadInputTest, AMissingMeshAndMeshesOfAnInlineUrdf) {
  testing::TempDir dir;
  const std::string urdf = Arm("0 0 0.1", "lower=\"-1\" upper=\"1\"", "package://pkg/meshes/b.obj");
  dir.Write("pkg/urdf/arm.urdf", urdf);
  RobotSearchPath path;
  path.dirs.emplace_back(dir.path());
  RobotSource s = Inline(urdf);
  s.urdf_file = ResolveRobotFile("package://pkg/urdf/arm.urdf", path, "", "URDF");
  EXPECT_EQ(s.urdf_file->display, "pkg/urdf/arm.urdf");
  EXPECT_THAT(ErrorOf(s, path),
              AllOf(HasSubstr("pkg/urdf/arm.urdf"), HasSubstr("link 'b'"),
                    HasSubstr("mesh 'pkg/meshes/b.obj' not found in the robot search path")));
  // An inline URDF names no file at all, present or not.
  EXPECT_THAT(ErrorOf(Inline(urdf), path), HasSubstr("an inline URDF may not name files"));
  // A mesh that is there but is not a mesh.
  dir.Write("pkg/meshes/b.obj", "this is not an OBJ file\n");
  EXPECT_THAT(ErrorOf(s, path), AllOf(HasSubstr("pkg/meshes/b.obj"), HasSubstr("mesh")));
  // A real one loads, relative to the URDF's directory too.
  dir.Write("pkg/meshes/b.obj",
            "v -0.05 -0.05 -0.05\nv 0.05 -0.05 -0.05\nv 0 0.05 -0.05\nv 0 0 0.05\n"
            "f 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n");
  EXPECT_EQ(ErrorOf(s, path), "");
  const std::string relative = Arm("0 0 0.1", "lower=\"-1\" upper=\"1\"", "../meshes/b.obj");
  dir.Write("pkg/urdf/relative.urdf", relative);
  RobotSource r = Inline(relative);
  r.urdf_file = ResolveRobotFile("package://pkg/urdf/relative.urdf", path, "", "URDF");
  EXPECT_EQ(ErrorOf(r, path), "");
}

TEST(RobotDescriptionBadInputTest, NamesOutsideTheSearchPathAreRefused) {
  testing::TempDir dir;
  testing::TempDir outside;
  outside.Write("secret.obj", "v 0 0 0\n");
  dir.Write("pkg/urdf/arm.urdf", Arm());
  std::filesystem::create_symlink(outside.path(), dir.File("pkg/escape"));
  RobotSearchPath path;
  path.dirs.emplace_back(dir.path() + "/pkg/..");  // a search-path entry may itself be unnormalised
  for (const std::string name : {"package://../outside.urdf", "package://pkg/../../x.urdf",
                                 "/etc/passwd", "file:///etc/passwd", "http://example.com/arm.urdf",
                                 "pkg/escape/secret.obj", "../secret.obj"}) {
    try {
      (void)ResolveRobotFile(name, path, "pkg/urdf", "mesh");
      ADD_FAILURE() << name << " was resolved";
    } catch (const std::invalid_argument& e) {
      EXPECT_THAT(e.what(), HasSubstr("mesh '")) << name;
      // The refusal never names the server's directories.
      EXPECT_THAT(e.what(), ::testing::Not(HasSubstr(dir.path()))) << name;
    }
  }
  // Inside it: found, and displayed relative to its search-path directory.
  const RobotFile ok = ResolveRobotFile("package://pkg/urdf/arm.urdf", path, "", "URDF");
  EXPECT_EQ(ok.display, "pkg/urdf/arm.urdf");
  EXPECT_TRUE(std::filesystem::is_regular_file(ok.path));
}

TEST(RobotDescriptionBadInputTest, AUrdfOrADescriptionOverItsSizeCap) {
  RobotDescriptionParams params;
  params.max_urdf_bytes = 512;
  EXPECT_THAT(ErrorOf(Inline(Arm()), {}, params), HasSubstr("over the URDF size cap of 512"));
  RobotSource s = Inline(Arm());
  s.description_text = std::string(2000, ' ') + "{}";
  params.max_urdf_bytes = 1 << 20;
  params.max_description_bytes = 1000;
  EXPECT_THAT(ErrorOf(s, {}, params), HasSubstr("over the description size cap of 1000"));
}

TEST(RobotDescriptionBadInputTest, ASphereCoverOverItsCountCap) {
  RobotDescriptionParams params;
  params.max_spheres = 2;
  EXPECT_THAT(ErrorOf(Inline(Arm()), {}, params),
              AllOf(HasSubstr("inline URDF"), HasSubstr("more than 2 spheres")));
  params = RobotDescriptionParams{};
  params.cover.tolerance = 0.002;
  params.cover.max_spheres_per_shape = 4;
  EXPECT_THAT(ErrorOf(Inline(Arm()), {}, params),
              AllOf(HasSubstr("link 'b'"), HasSubstr("needs more than 4 spheres")));
}

TEST(RobotDescriptionBadInputTest, HeldJointsMustExistAndBeWithinTheirLimits) {
  RobotSource s = Inline(Arm());
  s.held_joints = {{"j7", 0.0}};
  EXPECT_THAT(ErrorOf(s), HasSubstr("held joint 'j7' is not a joint"));
  s.held_joints = {{"j2", 3.0}};
  EXPECT_THAT(ErrorOf(s), HasSubstr("outside its limits"));
}

}  // namespace
}  // namespace foresight::planning
