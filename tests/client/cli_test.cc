// Runs the real `foresight` binary the way a user does and checks what they see.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "tests/testing/run_command.h"
#include "tests/testing/temp_dir.h"

namespace {

using foresight::testing::DataDir;
using foresight::testing::TempDir;
using ::testing::HasSubstr;
using ::testing::Not;

using CliRun = foresight::testing::CommandRun;
using foresight::testing::RunCommand;

CliRun Foresight(const std::string& args) {
  return RunCommand(std::string(FORESIGHT_CLI) + " " + args);
}

int CountLines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

TEST(Cli, HelpListsTheCommands) {
  const CliRun r = Foresight("--help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_THAT(r.out, HasSubstr("train"));
  EXPECT_THAT(r.out, HasSubstr("inspect"));
  EXPECT_THAT(r.out, HasSubstr("synth"));
  const CliRun t = Foresight("train --help");
  EXPECT_EQ(t.exit_code, 0);
  EXPECT_THAT(t.out, HasSubstr("--components"));
  EXPECT_THAT(t.out, HasSubstr("--seed"));
}

TEST(Cli, UsageErrorsExitNonZero) {
  EXPECT_EQ(Foresight("").exit_code, 2);
  EXPECT_EQ(Foresight("train --library /nonexistent --out x.fsb").exit_code, 2);
  EXPECT_EQ(Foresight("frobnicate").exit_code, 2);
}

// eval loo writes its table and refuses to store a calibration for an expert the bundle lacks
// before any work.
TEST(Cli, EvalLooCalibratesOnlyTheExpertsTheBundleHas) {
  TempDir dir;
  ASSERT_EQ(
      Foresight("synth --out " + dir.File("lib") + " --classes 3 --per-class 4 --seed 5").exit_code,
      0);
  const CliRun t = Foresight("train --library " + dir.File("lib/compound") + " --out " +
                             dir.File("plain.fsb") + " --components 3 --hand-weight 0");
  ASSERT_EQ(t.exit_code, 0) << t.out;
  const std::string loo = "eval loo --library " + dir.File("lib/compound") +
                          " --components 3 --hand-components 3 --out " + dir.File("r.csv") +
                          " --calibrate " + dir.File("plain.fsb");
  const CliRun refused = Foresight(loo);
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_THAT(refused.out, HasSubstr("has no hand GMM in class 'class_0'"));
  EXPECT_FALSE(std::filesystem::exists(dir.File("r.csv"))) << "refused before any work";
  const CliRun stored = Foresight(loo + " --hand-weight 0 --outcomes " + dir.File("outcomes.csv"));
  ASSERT_EQ(stored.exit_code, 0) << stored.out;
  EXPECT_THAT(stored.out, HasSubstr("stored the classifier settings and calibration"));
  EXPECT_THAT(stored.out, HasSubstr("outcomes.csv"));
  std::ifstream csv(dir.File("r.csv"));
  int lines = 0;
  for (std::string line; std::getline(csv, line);) ++lines;
  EXPECT_EQ(lines, 21) << "a header and one row per observed fraction";
  std::ifstream outcomes(dir.File("outcomes.csv"));
  std::string header;
  std::getline(outcomes, header);
  EXPECT_EQ(header.rfind("seed,class,trajectory,index,fraction,predicted,correct", 0), 0u);
  lines = 0;
  for (std::string line; std::getline(outcomes, line);) ++lines;
  EXPECT_EQ(lines, 12 * 20) << "one row per trajectory and observed fraction";
}

// eval creates the directories its outputs go in, and refuses a path it cannot write before the
// evaluation (which can take minutes) rather than after it.
TEST(Cli, EvalPreparesItsOutputsBeforeAnyWork) {
  TempDir dir;
  ASSERT_EQ(
      Foresight("synth --out " + dir.File("lib") + " --classes 3 --per-class 4 --seed 5").exit_code,
      0);
  const std::string loo = "eval loo --library " + dir.File("lib/compound") +
                          " --components 3 --hand-components 3 --out ";
  const CliRun blocked = Foresight(loo + dir.File("lib/compound/compound_0.csv") + "/r.csv");
  EXPECT_EQ(blocked.exit_code, 1);
  EXPECT_THAT(blocked.out, HasSubstr("cannot create the output directory"));
  EXPECT_THAT(blocked.out, Not(HasSubstr("trajectories,"))) << "refused before the evaluation";
  const CliRun directory = Foresight(loo + dir.File("r.csv") + " --outcomes " + dir.File("lib"));
  EXPECT_EQ(directory.exit_code, 1);
  EXPECT_THAT(directory.out, HasSubstr("is a directory"));
  EXPECT_FALSE(std::filesystem::exists(dir.File("r.csv")));
  EXPECT_EQ(Foresight(loo + dir.File("r.csv") + " --calibration-loss median").exit_code, 2);
  const CliRun made =
      Foresight(loo + dir.File("new/r.csv") + " --plot " + dir.File("new/plots/r.svg") +
                " --outcomes " + dir.File("other/o.csv") + " --calibration-loss log");
  ASSERT_EQ(made.exit_code, 0) << made.out;
  EXPECT_THAT(made.out, HasSubstr("calibration test: worst ECE"));
  EXPECT_TRUE(std::filesystem::exists(dir.File("new/r.csv")));
  EXPECT_TRUE(std::filesystem::exists(dir.File("new/plots/r.svg")));
  EXPECT_TRUE(std::filesystem::exists(dir.File("other/o.csv")));
}

TEST(Cli, SynthTrainInspectRoundTrip) {
  TempDir dir;
  const CliRun s =
      Foresight("synth --out " + dir.File("lib") + " --classes 3 --per-class 4 --seed 5");
  ASSERT_EQ(s.exit_code, 0) << s.out;
  const CliRun t = Foresight("train --library " + dir.File("lib/compound") + " --out " +
                             dir.File("m.fsb") + " --components 3 --seed 2");
  ASSERT_EQ(t.exit_code, 0) << t.out;
  EXPECT_THAT(t.out, HasSubstr("SYNTHETIC"));
  EXPECT_THAT(t.out, HasSubstr("class_2"));
  const CliRun i = Foresight("inspect " + dir.File("m.fsb"));
  ASSERT_EQ(i.exit_code, 0) << i.out;
  EXPECT_THAT(i.out, HasSubstr("3 classes, 3 Gaussians per class"));
  EXPECT_THAT(i.out, HasSubstr("and 10 over [phase, hand displacement] at weight 0.5"));
  EXPECT_THAT(i.out, HasSubstr("over [phase, joint angles] (PelvisTransX, PelvisTransY, "
                               "PelvisTransZ relative to the first posture)"));
  // The raw layout trains too, into a directory that does not exist yet; without the hand
  // expert and on absolute postures when asked.
  EXPECT_EQ(Foresight("train --library " + dir.File("lib/raw") + " --out " +
                      dir.File("new/dir/r.fsb") + " --components 3 --hand-weight 0 --absolute")
                .exit_code,
            0);
  const CliRun r = Foresight("inspect " + dir.File("new/dir/r.fsb"));
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_THAT(r.out, HasSubstr("over [phase, joint angles] (absolute postures); "));
  EXPECT_THAT(r.out, Not(HasSubstr("hand displacement")));
  // An output directory that cannot be created is refused before any training.
  const CliRun bad = Foresight("train --library " + dir.File("lib/compound") + " --out " +
                               dir.File("m.fsb") + "/sub/x.fsb --components 3");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_THAT(bad.out, HasSubstr("cannot create the output directory"));
  EXPECT_THAT(bad.out, ::testing::Not(HasSubstr("training")));
}

TEST(Cli, InspectRefusesATruncatedBundleWithOneLine) {
  TempDir dir;
  ASSERT_EQ(Foresight("synth --out " + dir.File("lib") + " --classes 2 --per-class 3").exit_code,
            0);
  ASSERT_EQ(Foresight("train --library " + dir.File("lib/compound") + " --out " +
                      dir.File("m.fsb") + " --components 2")
                .exit_code,
            0);
  std::ifstream in(dir.File("m.fsb"), std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string bytes = ss.str();
  dir.Write("t.fsb", bytes.substr(0, bytes.size() / 2));
  const CliRun r = Foresight("inspect " + dir.File("t.fsb"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(CountLines(r.out), 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("truncated"));
  dir.Write("g.fsb", "not a bundle at all");
  const CliRun g = Foresight("inspect " + dir.File("g.fsb"));
  EXPECT_EQ(g.exit_code, 1);
  EXPECT_THAT(g.out, HasSubstr("not a Foresight model bundle"));
}

TEST(Cli, TrainOnRafi8NamesTheCorruptTrajectory) {
  const std::string lib = DataDir("rafi8");
  if (lib.empty()) GTEST_SKIP() << "real recordings not present at " << FORESIGHT_DATA_DIR;
  TempDir dir;
  const CliRun r = Foresight("train --library " + lib + " --out " + dir.File("m.fsb"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("skipped corrupt trajectory 0 of "));
  EXPECT_THAT(r.out, HasSubstr("compound_6.csv (line 1)"));
  EXPECT_THAT(r.out, HasSubstr("class_7"));
  const CliRun strict =
      Foresight("train --strict --library " + lib + " --out " + dir.File("s.fsb"));
  EXPECT_EQ(strict.exit_code, 1);
  EXPECT_THAT(strict.out, HasSubstr("compound_6.csv:1: trajectory 0 is corrupt"));
}

TEST(Cli, TrainReportsMalformedLibrary) {
  TempDir dir;
  dir.Write("lib/compound_0.csv", "0,1,2\n");
  dir.Write("lib/compound_1.csv", "0,1,2\n");
  const CliRun r = Foresight("train --library " + dir.File("lib") + " --out " + dir.File("m.fsb"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.out, HasSubstr("compound_0.csv:1: expected 13 columns"));
  EXPECT_THAT(r.out, Not(HasSubstr("wrote")));
}

// A short tick benchmark prints one JSON object with the tick figures and the cost of one
// evaluation as a rollout and as a candidate, per sphere too. Its default scene is found from any
// working directory (the test runs in the build tree).
TEST(Cli, BenchTickPrintsTheTicksAndTheCostPerEvaluation) {
  const CliRun r = Foresight(
      "bench tick --ticks 3 --warmup 0 --tasks 1 --iterations 2 --waypoints 8 --threads 1 --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("\"ticks\": 3,"));
  EXPECT_THAT(r.out, HasSubstr("\"spheres\": 25,"));
  const auto figure = [&](const std::string& key) {
    const size_t at = r.out.find("\"" + key + "\": ");
    if (at == std::string::npos) return -1.0;
    return std::stod(r.out.substr(at + key.size() + 4));
  };
  EXPECT_GT(figure("median_ms"), 0.0);
  const double rollout = figure("rollout_cost_us");
  const double candidate = figure("candidate_cost_us");
  EXPECT_GT(rollout, 0.0) << r.out;
  EXPECT_GT(candidate, 0.0) << r.out;
  // The per-sphere figure is the rollout's over 8 waypoints of 25 spheres (both printed to 3
  // decimals).
  EXPECT_NEAR(figure("rollout_cost_ns_per_sphere_waypoint"), 1e3 * rollout / (8 * 25),
              1e-3 + 1e3 * 1e-3 / (8 * 25));
}

// robot inspect on the PR2 this repository ships: the chain, its limits and their sources, the
// cover, and a picture of it with one circle per sphere in each of its views.
TEST(Cli, RobotInspectPrintsTheChainLimitsAndCoverAndDrawsIt) {
  TempDir dir;
  const CliRun r = Foresight(
      "robot inspect package://drake_models/pr2_description/urdf/pr2_simplified.urdf --base "
      "base_footprint --tip r_gripper_tool_frame --description "
      "package://drake_models/pr2_description/urdf/pr2_right_arm.json --joint "
      "torso_lift_joint=0.1 --svg " +
      dir.File("pr2.svg"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("base_footprint -> r_gripper_tool_frame, 7 DoF"));
  EXPECT_THAT(r.out, HasSubstr("r_elbow_flex_joint"));
  EXPECT_THAT(r.out, HasSubstr("(default)"));
  EXPECT_THAT(r.out, HasSubstr("sphere cover: 25 spheres"));
  std::ifstream in(dir.File("pr2.svg"));
  std::ostringstream svg;
  svg << in.rdbuf();
  EXPECT_THAT(svg.str(), HasSubstr("<svg"));
  int circles = 0;
  for (size_t at = svg.str().find("<circle"); at != std::string::npos;
       at = svg.str().find("<circle", at + 1)) {
    ++circles;
  }
  EXPECT_GE(circles, 3 * 25) << "every sphere in each of the three views";
}

// A bad robot file exits 1 with the file and the reason, and writes no picture.
TEST(Cli, RobotInspectRefusesBadFilesWithTheFileAndTheReason) {
  TempDir dir;
  // A root with two branches: r -> a -> b (revolute) and r -> c.
  const auto tree = [](const std::string& limits) {
    return "<robot name='arm'><link name='r'/><link name='a'/><link name='b'/><link name='c'/>"
           "<joint name='fa' type='fixed'><parent link='r'/><child link='a'/></joint>"
           "<joint name='fc' type='fixed'><parent link='r'/><child link='c'/></joint>"
           "<joint name='j' type='revolute'><parent link='a'/><child link='b'/>"
           "<axis xyz='0 0 1'/><limit " +
           limits + " velocity='1' effort='1'/></joint></robot>";
  };
  dir.Write("bad.urdf", "<robot name='x'><link name='a'>");
  dir.Write("limits.urdf", tree("lower='1' upper='-1'"));
  dir.Write("tree.urdf", tree("lower='-1' upper='1'"));
  const std::string svg = " --svg " + dir.File("bad.svg");
  const CliRun malformed =
      Foresight("robot inspect " + dir.File("bad.urdf") + " --base a --tip b" + svg);
  EXPECT_EQ(malformed.exit_code, 1) << malformed.out;
  EXPECT_THAT(malformed.out, HasSubstr("bad.urdf"));
  EXPECT_THAT(malformed.out, HasSubstr("malformed"));
  const CliRun limits =
      Foresight("robot inspect " + dir.File("limits.urdf") + " --base a --tip b" + svg);
  EXPECT_EQ(limits.exit_code, 1) << limits.out;
  EXPECT_THAT(limits.out, HasSubstr("limits.urdf"));
  EXPECT_THAT(limits.out, HasSubstr("lower limit 1 is above upper limit -1"));
  const CliRun unconnected =
      Foresight("robot inspect " + dir.File("tree.urdf") + " --base a --tip c" + svg);
  EXPECT_EQ(unconnected.exit_code, 1) << unconnected.out;
  EXPECT_THAT(unconnected.out, HasSubstr("tree.urdf"));
  EXPECT_THAT(unconnected.out, HasSubstr("'c'"));
  const CliRun bare =
      Foresight("robot inspect " + dir.File("tree.urdf") + " --base a --tip b" + svg);
  EXPECT_EQ(bare.exit_code, 1) << "no collision geometry at all: " << bare.out;
  EXPECT_THAT(bare.out, HasSubstr("collision geometry"));
  EXPECT_FALSE(std::filesystem::exists(dir.File("bad.svg")));
}

}  // namespace
