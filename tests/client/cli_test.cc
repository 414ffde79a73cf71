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

}  // namespace
