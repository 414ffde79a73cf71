#include "core/planning/scene.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/planning/trajectory_cost.h"
#include "tests/testing/robots.h"
#include "tests/testing/temp_dir.h"

namespace foresight::planning {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

std::string ScenePath(const std::string& name) {
  return std::string(FORESIGHT_SOURCE_DIR) + "/scenes/" + name;
}

std::string ReadText(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

nlohmann::json SceneJson() {
  return nlohmann::json::parse(ReadText(ScenePath("pr2_two_cups.json")));
}

// The message ParseScene throws for `j`, or "" when it loads.
std::string ErrorOf(const nlohmann::json& j) {
  try {
    static_cast<void>(ParseScene(j.dump(), "edited.json"));
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

double Deg(double d) { return d * kPi / 180.0; }

TEST(SceneTest, LoadsThePaperTableTopScene) {
  const Scene scene = LoadScene(ScenePath("pr2_two_cups.json"));
  EXPECT_EQ(scene.name, "PR2TwoCups");
  ASSERT_GE(scene.obstacles.size(), 3u);
  const Primitive& table = scene.obstacles[0];
  EXPECT_EQ(table.name, "table");
  EXPECT_EQ(table.type, ShapeType::kBox);
  EXPECT_TRUE(table.size.isApprox(Eigen::Vector3d(1.40, 0.70, 0.02)));
  EXPECT_NEAR(table.X_WS.translation().z() + 0.5 * table.size.z(), 0.72, 1e-12);  // top surface
  int cups = 0;
  for (const Primitive& p : scene.obstacles) cups += p.name.rfind("cup", 0) == 0 ? 1 : 0;
  EXPECT_EQ(cups, 2);
  EXPECT_NEAR(scene.robot.X_WB.translation().x(), 0.897, 1e-12);
  EXPECT_NEAR(Eigen::AngleAxisd(scene.robot.X_WB.linear()).angle(), Deg(164.95), 1e-6);
  EXPECT_NEAR(scene.robot.joint_positions.at("torso_lift_joint"), 0.237, 1e-12);
  EXPECT_EQ(scene.robot.model->dof(), 7);
  EXPECT_EQ(scene.robot.base_link, "base_footprint");
  EXPECT_EQ(scene.robot.tip_link, "r_gripper_tool_frame");
  EXPECT_EQ(scene.robot.urdf, "package://drake_models/pr2_description/urdf/pr2_simplified.urdf");
  EXPECT_NEAR(scene.human_pelvis.yaw, Deg(93.96), 1e-6);
  // The IROS offset of the recording frame (data README, "Frames").
  EXPECT_DOUBLE_EQ(scene.human_frame.x, 0.10);
  EXPECT_DOUBLE_EQ(scene.human_frame.y, 0.50);
  EXPECT_DOUBLE_EQ(scene.human_frame.z, 0.15);
  EXPECT_DOUBLE_EQ(scene.human_frame.yaw, 0.0);
  ASSERT_EQ(scene.goals.size(), 2u);
  EXPECT_EQ(scene.GoalIndex("cup2"), 1);
  EXPECT_THAT([&] { static_cast<void>(scene.GoalIndex("cup3")); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("cup1, cup2")));
  // Robot-frame obstacles were moved into the world: the torso box, given in torso_lift_link
  // (which the torso height raises), sits behind the shoulder where the Move3D model has it.
  const RobotModel robot = MakeRobotModel(scene);
  int found = 0;
  for (const Primitive& p : scene.obstacles) {
    if (p.name != "robot_torso") continue;
    ++found;
    const Eigen::Vector3d expected = robot.X_WB() * Eigen::Vector3d(-0.168, 0.0, 0.624 + 0.237);
    EXPECT_TRUE(p.X_WS.translation().isApprox(expected, 1e-12));
  }
  EXPECT_EQ(found, 1);
}

// The paper's Move3D configurations (models.md 3) put our tool frame on the scene's virtual hand
// targets: x and y within 2 mm; z higher by Move3D's shoulder offset (0.802 - 0.790675 m).
TEST(SceneTest, MoveThreeDConfigurationsReachTheirHandTargets) {
  const Scene scene = LoadScene(ScenePath("pr2_two_cups.json"));
  const RobotModel robot = MakeRobotModel(scene);
  const struct {
    double deg[7];
    Eigen::Vector3d target;
  } cases[] = {
      {{-53.858, 59.474, -72.947, -133.0, -69.66, -50.289, 179.155}, {0.624, -0.535, 0.960}},
      {{-6.816, 10.161, -69.222, 0.0, -29.592, -19.23, 106.812}, {-0.060, -0.552, 0.873}},
      {{4.003, 9.875, -103.418, -31.268, -2.16, -69.222, 179.155}, {0.327, -0.903, 0.844}},
  };
  for (const auto& c : cases) {
    Eigen::VectorXd q(robot.dof());
    for (int j = 0; j < robot.dof(); ++j) q[j] = Deg(c.deg[j]);
    const Eigen::Vector3d tool = robot.TipPose(q).translation();
    EXPECT_NEAR(tool.x(), c.target.x(), 2e-3);
    EXPECT_NEAR(tool.y(), c.target.y(), 2e-3);
    EXPECT_NEAR(c.target.z() - tool.z(), 0.802 - 0.790675, 2e-3);
  }
}

TEST(SceneTest, StoredStartAndGoalsAreValidAndFreeOfObstacleCost) {
  // The arms of other projects come from the shared robot descriptions on the search path.
  RobotLoadOptions robots;
  robots.search_path = foresight::testing::TestRobotPath();
  for (const char* file : {"pr2_two_cups.json", "pr2_two_cups_facing.json", "panda_two_cups.json",
                           "ur3e_two_cups.json", "iiwa14_two_cups.json"}) {
    const Scene scene = LoadScene(ScenePath(file), robots);
    auto robot = std::make_shared<const RobotModel>(MakeRobotModel(scene));
    auto sdf = std::make_shared<const SignedDistanceField>(BuildSceneDistanceField(scene, *robot));
    CostParams params;
    params.smoothness_weight = 0.0;
    const TrajectoryCost cost(robot, sdf, params);
    CostWorkspace ws;
    EXPECT_TRUE(cost.IsValid(scene.start, ws)) << file;
    for (const TaskGoal& goal : scene.goals) {
      EXPECT_TRUE(robot->WithinLimits(goal.configuration)) << file << " " << goal.name;
      EXPECT_TRUE(cost.IsValid(goal.configuration, ws)) << file << " " << goal.name;
      bool collides = true;
      EXPECT_EQ(cost.StateCost(goal.configuration, ws, &collides, nullptr), 0.0)
          << file << " " << goal.name;
      ASSERT_TRUE(goal.tool_position_W.has_value());
      const Eigen::Vector3d tool = robot->TipPose(goal.configuration).translation();
      EXPECT_LT((tool - *goal.tool_position_W).norm(), 1e-3) << file << " " << goal.name;
      // "Above the cup": over a cup's axis, above its rim.
      bool above_a_cup = false;
      for (const Primitive& p : scene.obstacles) {
        if (p.type != ShapeType::kCylinder) continue;
        const Eigen::Vector3d c = p.X_WS.translation();
        above_a_cup = above_a_cup || (std::hypot(tool.x() - c.x(), tool.y() - c.y()) < 1e-3 &&
                                      tool.z() > c.z() + 0.5 * p.length);
      }
      EXPECT_TRUE(above_a_cup) << file << " " << goal.name;
    }
  }
}

TEST(SceneTest, DistanceFieldSeesTheTable) {
  const Scene scene = LoadScene(ScenePath("pr2_two_cups.json"));
  const RobotModel robot = MakeRobotModel(scene);
  const SignedDistanceField sdf = BuildSceneDistanceField(scene, robot);
  // 0.1 m above the table top, away from the cups and the robot.
  EXPECT_NEAR(sdf.Distance(Eigen::Vector3d(-0.4, -0.9, 0.82)), 0.10, 0.01);
  EXPECT_NEAR(sdf.Distance(Eigen::Vector3d(-0.4, -0.9, 0.745)), 0.025, 0.005);
  // The 2 cm top is thinner than a cell: inside it the field cannot go much below zero, but it
  // stays under any sphere radius, so a sphere centred there still collides.
  EXPECT_LT(sdf.Distance(Eigen::Vector3d(-0.4, -0.9, 0.71)), 0.01);
  EXPECT_TRUE(sdf.bounds().contains(robot.ReachBoxW().intersection(scene.workspace).center()));
}

TEST(SceneTest, SphereObstaclesLoadWhereTheyArePlacedAndRefuseAnOrientation) {
  nlohmann::json j = SceneJson();
  j["obstacles"].push_back(
      {{"name", "ball"}, {"type", "sphere"}, {"position", {2, 2, 2}}, {"radius", 0.05}});
  j["obstacles"].push_back({{"name", "knob"},
                            {"type", "sphere"},
                            {"frame", "robot_base"},
                            {"position", {0.1, 0.0, 0.3}},
                            {"radius", 0.02}});
  const Scene scene = ParseScene(j.dump(), "edited.json");
  const Primitive& ball = scene.obstacles[scene.obstacles.size() - 2];
  EXPECT_EQ(ball.name, "ball");
  EXPECT_EQ(ball.type, ShapeType::kSphere);
  EXPECT_DOUBLE_EQ(ball.radius, 0.05);
  EXPECT_TRUE(ball.X_WS.translation().isApprox(Eigen::Vector3d(2, 2, 2)));
  EXPECT_TRUE(ball.X_WS.linear().isIdentity());
  const Primitive& knob = scene.obstacles.back();
  const Eigen::Vector3d p_WK = MakeRobotModel(scene).X_WB() * Eigen::Vector3d(0.1, 0.0, 0.3);
  EXPECT_TRUE(knob.X_WS.translation().isApprox(p_WK));

  j["obstacles"].back()["rpy"] = {0, 0, 1};
  EXPECT_THAT(ErrorOf(j), AllOf(HasSubstr("/obstacles/7/rpy"), HasSubstr("unknown key 'rpy'")));
}

TEST(SceneTest, RejectsUnknownKeysWithTheirPath) {
  nlohmann::json j = SceneJson();
  j["colour"] = "red";
  EXPECT_THAT(ErrorOf(j), AllOf(HasSubstr("edited.json"), HasSubstr("/colour"),
                                HasSubstr("unknown key 'colour'")));
  j = SceneJson();
  j["obstacles"][1]["colour"] = "blue";
  EXPECT_THAT(ErrorOf(j), HasSubstr("edited.json: /obstacles/1/colour: unknown key"));
  j = SceneJson();
  j["robot"]["mount"]["yaw"] = 0.0;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/robot/mount/yaw: unknown key"));
}

TEST(SceneTest, RejectsMissingFieldsAndWrongTypes) {
  nlohmann::json j = SceneJson();
  j["robot"].erase("tip_link");
  EXPECT_THAT(ErrorOf(j), HasSubstr("edited.json: /robot: missing required field 'tip_link'"));
  j = SceneJson();
  j["human"]["pelvis"].erase("yaw");
  EXPECT_THAT(ErrorOf(j), HasSubstr("/human/pelvis: missing required field 'yaw'"));
  j = SceneJson();
  j["robot"]["joint_positions"]["torso_lift_joint"] = "high";
  EXPECT_THAT(ErrorOf(j),
              HasSubstr("/robot/joint_positions/torso_lift_joint: expected a number, got string"));
  j = SceneJson();
  j["robot"]["urdf_xml"] = "<robot/>";
  EXPECT_THAT(ErrorOf(j), HasSubstr("give one of 'urdf'"));
  j = SceneJson();
  j["robot"]["start"] = {0.0, 0.0};
  EXPECT_THAT(ErrorOf(j), HasSubstr("/robot/start: expected 7 numbers, got 2"));
  j = SceneJson();
  j["obstacles"][0]["type"] = "cone";
  EXPECT_THAT(ErrorOf(j), HasSubstr("/obstacles/0/type: unknown obstacle type \"cone\""));
  j = SceneJson();
  j["version"] = 3;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/version: unsupported version 3"));
  j = SceneJson();
  j["version"] = 1;
  EXPECT_THAT(ErrorOf(j), HasSubstr("version 1 scenes name a compiled-in robot"));
}

TEST(SceneTest, RejectsNonFiniteNegativeAndOutOfLimitValues) {
  // JSON has no NaN; an overflowing literal is the way a non-finite number reaches the loader.
  std::string text = ReadText(ScenePath("pr2_two_cups.json"));
  const std::string torso = "\"torso_lift_joint\": 0.237";
  ASSERT_NE(text.find(torso), std::string::npos);
  text.replace(text.find(torso), torso.size(), "\"torso_lift_joint\": 1e999");
  EXPECT_THROW(static_cast<void>(ParseScene(text, "overflow.json")), std::invalid_argument);
  try {
    static_cast<void>(ParseScene(text, "overflow.json"));
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("overflow.json"));
  }

  nlohmann::json j = SceneJson();
  j["obstacles"][0]["size"][1] = -0.7;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/obstacles/0/size/1: must be positive, got -0.7"));
  j = SceneJson();
  j["obstacles"][1]["radius"] = 0.0;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/obstacles/1/radius: must be positive"));
  j = SceneJson();
  j["robot"]["start"][3] = 0.5;  // elbow flex upper limit is 0
  EXPECT_THAT(ErrorOf(j), AllOf(HasSubstr("/robot/start/3"), HasSubstr("r_elbow_flex_joint")));
  j = SceneJson();
  j["robot"]["goals"][1]["configuration"][1] = 2.0;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/robot/goals/1/configuration/1"));
  j = SceneJson();
  j["robot"]["joint_positions"]["torso_lift_joint"] = 0.5;
  EXPECT_THAT(ErrorOf(j), AllOf(HasSubstr("/robot"), HasSubstr("torso_lift_joint"),
                                HasSubstr("outside its limits")));
  j = SceneJson();
  j["workspace"]["max"][2] = -1.0;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/workspace/max"));
}

// Finite but absurd numbers once passed: a cylinder of radius 1e308 was silently ignored, and a
// distance field of 1 m over +-1e12 m overflowed its int node count and lost every obstacle.
TEST(SceneTest, RejectsMagnitudesBeyondAnyRobotCell) {
  nlohmann::json j = SceneJson();
  j["obstacles"][1]["radius"] = 1e308;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/obstacles/1/radius: 1e+308 is beyond +-10000"));
  j = SceneJson();
  j["obstacles"][0]["position"][0] = -2e4;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/obstacles/0/position/0"));
  j = SceneJson();
  j["distance_field"] = {
      {"resolution", 1.0}, {"min", {-1e12, -1e12, -1e12}}, {"max", {1e12, 1e12, 1e12}}};
  EXPECT_THAT(ErrorOf(j), HasSubstr("/distance_field/min/0"));
  j = SceneJson();
  j["distance_field"]["resolution"] = 1e-300;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/distance_field/resolution: must be in [0.001, 10] m"));
  j = SceneJson();
  j["distance_field"]["max_distance"] = 50.0;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/distance_field/max_distance: must be at most 10 m"));
  j = SceneJson();
  j["human"]["pelvis"]["yaw"] = 1e5;
  EXPECT_THAT(ErrorOf(j), HasSubstr("/human/pelvis/yaw"));
}

// The largest field a scene may ask for is refused before any sampling, whatever its numbers.
TEST(SceneTest, DistanceFieldsBeyondTheirBoundsAreRefusedBeforeTheBuild) {
  nlohmann::json j = SceneJson();
  j["distance_field"] = {{"resolution", 0.001},
                         {"max_distance", 5.0},
                         {"min", {-1e4, -1e4, -1e4}},
                         {"max", {1e4, 1e4, 1e4}}};
  Scene scene = ParseScene(j.dump(), "huge.json");
  const RobotModel robot = MakeRobotModel(scene);
  EXPECT_THAT([&] { static_cast<void>(BuildSceneDistanceField(scene, robot)); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("exceed the limit")));
  // 20k boxes within 5 m of everything: refused on its work, in no time.
  j = SceneJson();
  j["distance_field"]["max_distance"] = 5.0;
  for (int i = 0; i < 20000; ++i) {
    j["obstacles"].push_back({{"name", "b" + std::to_string(i)},
                              {"type", "box"},
                              {"position", {0.001 * i, 0.0, 0.3}},
                              {"size", {0.01, 0.01, 0.01}}});
  }
  scene = ParseScene(j.dump(), "many.json");
  scene.distance_field.max_work = 1e8;
  EXPECT_THAT([&] { static_cast<void>(BuildSceneDistanceField(scene, robot)); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  HasSubstr("primitive-node evaluations, more than the limit of 1e+08")));
  scene.distance_field.max_obstacles = 1000;
  EXPECT_THAT([&] { static_cast<void>(BuildSceneDistanceField(scene, robot)); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  HasSubstr("obstacles exceed the limit of 1000")));
  // A raised cancel flag stops a build that is allowed.
  scene = LoadScene(ScenePath("pr2_two_cups.json"));
  const std::atomic<bool> cancel{true};
  EXPECT_THROW(static_cast<void>(BuildSceneDistanceField(scene, robot, &cancel)),
               foresight::Cancelled);
}

TEST(SceneTest, OctreeFilesMustLieInsideTheScenesDirectory) {
  foresight::testing::TempDir dir, elsewhere;
  elsewhere.Write("map.bt", "x");
  const std::vector<std::string> files = {elsewhere.File("map.bt"), elsewhere.File("none.bt"),
                                          "../outside.bt", "/etc/shadow"};
  for (const std::string& file : files) {
    nlohmann::json j = SceneJson();
    j["obstacles"].push_back(
        {{"name", "map"}, {"type", "octree"}, {"file", file}, {"position", {0.0, 0.0, 0.0}}});
    std::string error;
    try {
      static_cast<void>(ParseScene(j.dump(), "inline", dir.path()));
    } catch (const std::invalid_argument& e) {
      error = e.what();
    }
    // The same refusal whether the file exists or not.
    EXPECT_THAT(error, AllOf(HasSubstr("/obstacles/6/file"),
                             HasSubstr("must be a relative path inside the scene's directory")))
        << file;
    EXPECT_THAT(error, ::testing::Not(HasSubstr("not found"))) << file;
  }
}

TEST(SceneTest, RejectsAGoalThatMissesItsStatedToolPosition) {
  nlohmann::json j = SceneJson();
  j["robot"]["goals"][0]["tool_position"][2] = 1.2;
  EXPECT_THAT(ErrorOf(j),
              AllOf(HasSubstr("/robot/goals/0/tool_position"), HasSubstr("recompute the goal")));
  j = SceneJson();
  j["robot"]["goals"][1]["name"] = "cup1";
  EXPECT_THAT(ErrorOf(j), HasSubstr("duplicate goal name 'cup1'"));
}

TEST(SceneTest, RejectsSyntaxErrorsAndDuplicateKeys) {
  EXPECT_THAT([] { static_cast<void>(ParseScene("{\"format\": ", "broken.json")); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  AllOf(HasSubstr("broken.json"), HasSubstr("line 1"))));
  std::string text = ReadText(ScenePath("pr2_two_cups.json"));
  const std::string torso = "\"torso_lift_joint\": 0.237";
  text.replace(text.find(torso), torso.size(), torso + ", \"torso_lift_joint\": 0.1");
  EXPECT_THAT([&] { static_cast<void>(ParseScene(text, "dup.json")); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  HasSubstr("duplicate key 'torso_lift_joint'")));
  EXPECT_THAT(
      [] { static_cast<void>(LoadScene("/nonexistent/scene.json")); },
      ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("/nonexistent/scene.json")));
}

TEST(SceneTest, OctreeObstaclesResolveRelativeToTheSceneFile) {
  foresight::testing::TempDir dir;
  nlohmann::json j = SceneJson();
  j["obstacles"].push_back({{"name", "map"},
                            {"type", "octree"},
                            {"file", "maps/missing.bt"},
                            {"position", {0.0, 0.0, 0.0}}});
  const std::string path = dir.Write("scene.json", j.dump(2));
  EXPECT_THAT([&] { static_cast<void>(LoadScene(path)); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  AllOf(HasSubstr("/obstacles/6/file"),
                        HasSubstr("'maps/missing.bt' not found in the scene's directory"))));
  dir.Write("maps/missing.bt", "not really an octree");
  const Scene scene = LoadScene(path);
  ASSERT_EQ(scene.octrees.size(), 1u);
  EXPECT_EQ(scene.octrees[0].path, std::filesystem::canonical(dir.File("maps/missing.bt")));
  EXPECT_EQ(scene.octrees[0].file, "maps/missing.bt");
  // The file is read when the field is built, and a bad file is reported by name.
  const RobotModel robot = MakeRobotModel(scene);
  EXPECT_THAT([&] { static_cast<void>(BuildSceneDistanceField(scene, robot)); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("missing.bt")));
}

}  // namespace
}  // namespace foresight::planning
