// `foresight replay` against the real foresight-server: a model trained here on a small synthetic
// library, a held-out synthetic motion (another seed), client-ticked replays compared tick by
// tick, the report, and the server's rich error for an unknown model.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tests/client/headless_chromium.h"
#include "tests/client/replay_testing.h"
#include "tests/server/server_process.h"
#include "tests/testing/temp_dir.h"

namespace {

using foresight::testing::Attribute;
using foresight::testing::CliRun;
using foresight::testing::Foresight;
using foresight::testing::ReadJsonLines;
using foresight::testing::Slurp;
using foresight::testing::TempDir;
using foresight::testing::WithoutTiming;
using ::testing::HasSubstr;

// foresight-server on 127.0.0.1 with a port of its choosing, stopped on destruction.
using Server = foresight::testing::ServerProcess;

class ReplayServerTest : public ::testing::Test {
 protected:
  // Trains and synthesizes through the CLI (as a user would), so this test links no model code.
  static void SetUpTestSuite() {
    dir_ = new TempDir;
    std::filesystem::create_directories(dir_->File("models"));
    setup_ =
        Foresight("synth --out " + dir_->File("train") + " --classes 3 --per-class 4 --seed 11");
    if (setup_.exit_code != 0) return;
    setup_ = Foresight("train --library " + dir_->File("train/compound") + " --out " +
                       dir_->File("models/small.fsb") +
                       " --components 2 --seed 1 --voxel-size 0.1 --surface-step 0.05 --threads 2");
    if (setup_.exit_code != 0) return;
    // Held out: same classes, another seed, never trained on.
    setup_ =
        Foresight("synth --out " + dir_->File("held") + " --classes 3 --per-class 1 --seed 12");
    if (setup_.exit_code != 0) return;
    server_ = new Server(dir_->File("models"), {"--scenes", FORESIGHT_SOURCE_DIR "/scenes"});
  }
  static void TearDownTestSuite() {
    delete server_;
    delete dir_;
  }

  static std::string Replay(const std::string& out, const std::string& extra) {
    return "replay --server " + server_->address() + " --motion " +
           dir_->File("held/raw/motion_001.csv") + " --scene pr2_two_cups --scenes-dir " +
           FORESIGHT_SOURCE_DIR + "/scenes --out " + dir_->File(out) +
           " --waypoints 16 --iterations 4 --rollouts 4 --tick-period 0.2 --tail 0.2 " + extra;
  }

  void SetUp() override {
    ASSERT_EQ(setup_.exit_code, 0) << setup_.out;
    ASSERT_TRUE(server_->started()) << server_->log();
  }

  static TempDir* dir_;
  static Server* server_;
  static CliRun setup_;
};

TempDir* ReplayServerTest::dir_ = nullptr;
Server* ReplayServerTest::server_ = nullptr;
CliRun ReplayServerTest::setup_;

TEST_F(ReplayServerTest, ClientTickedReplaysOfAHeldOutMotionAreIdentical) {
  const CliRun a = Foresight(Replay("a", "--model small --speed max --seed 9"));
  ASSERT_EQ(a.exit_code, 0) << a.out << server_->log();
  const CliRun b = Foresight(Replay("b", "--model small --speed max --seed 9 --no-report"));
  ASSERT_EQ(b.exit_code, 0) << b.out;
  const std::vector<nlohmann::json> la = ReadJsonLines(dir_->File("a/ticks.jsonl"));
  const std::vector<nlohmann::json> lb = ReadJsonLines(dir_->File("b/ticks.jsonl"));
  ASSERT_GT(la.size(), 3u);
  ASSERT_EQ(la.size(), lb.size());
  for (size_t i = 0; i < la.size(); ++i)
    EXPECT_EQ(WithoutTiming(la[i]), WithoutTiming(lb[i])) << "line " << i;
  // The first tick carries an occupancy keyframe, and the plan reaches one of the scene's tasks.
  EXPECT_EQ(la.front()["tick"]["occupancy"]["keyframe"], true);
  const nlohmann::json s = nlohmann::json::parse(Slurp(dir_->File("a/summary.json")));
  EXPECT_EQ(s["model"], "small");
  EXPECT_EQ(s["seed"], 9);
  EXPECT_THAT(std::vector<std::string>({"cup1", "cup2"}),
              ::testing::Contains(s["task_chosen"].get<std::string>()));
  EXPECT_EQ(s["ticks"].get<size_t>(), la.size());
  EXPECT_THAT(Slurp(dir_->File("a/report.html")), HasSubstr("\"tasks\":[\"cup1\",\"cup2\"]"));
}

// The report of a real replay, loaded in headless Chromium: no console errors, and the page drew
// the voxels the server predicted and every robot sphere.
TEST_F(ReplayServerTest, ReportOfARealReplayRendersInHeadlessChromium) {
  if (!std::filesystem::exists(foresight::testing::kChromium))
    GTEST_SKIP() << "chromium not installed";
  const CliRun r = Foresight(Replay("r", "--model small --speed max --quiet"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string page = dir_->File("r/report.html");
  const std::string html = Slurp(page);
  if (html.find("REVISION") == std::string::npos) GTEST_SKIP() << "built without three.js (no npm)";
  const foresight::testing::ChromiumRun run = foresight::testing::DumpDom(page, dir_->File("r"));
  ASSERT_TRUE(run.ok) << run.log;
  EXPECT_EQ(Attribute(run.dom, "body", "data-error"), "") << run.log;
  EXPECT_EQ(Attribute(run.dom, "html", "data-console-errors"), "0") << run.log;
  EXPECT_THAT(run.log, ::testing::Not(HasSubstr("Uncaught")));
  EXPECT_EQ(Attribute(run.dom, "body", "data-rendered"), "1");
  const std::vector<nlohmann::json> ticks = ReadJsonLines(dir_->File("r/ticks.jsonl"));
  EXPECT_EQ(Attribute(run.dom, "body", "data-ticks"), std::to_string(ticks.size()));
  // The first tick's keyframe is the page's first view when no later tick holds more voxels;
  // in any case the page shows a non-empty occupancy and the robot.
  EXPECT_GT(std::stoi("0" + Attribute(run.dom, "body", "data-voxels")), 0);
  EXPECT_GT(std::stoi("0" + Attribute(run.dom, "body", "data-spheres")), 10);
  EXPECT_GT(std::stoi("0" + Attribute(run.dom, "body", "data-painted")), 5000);
}

TEST_F(ReplayServerTest, TimedReplayRunsOnTheServerClock) {
  const CliRun r = Foresight(Replay("t", "--model small --speed 1 --quiet --no-report"));
  ASSERT_EQ(r.exit_code, 0) << r.out << server_->log();
  const nlohmann::json s = nlohmann::json::parse(Slurp(dir_->File("t/summary.json")));
  EXPECT_GE(s["ticks"].get<int>(), 1);
  EXPECT_EQ(s["status"], "OK");
}

TEST_F(ReplayServerTest, UnknownModelIsAServerErrorWithItsField) {
  const CliRun r = Foresight(Replay("e", "--model no-such-model --speed max"));
  EXPECT_EQ(r.exit_code, 4) << r.out;
  EXPECT_THAT(r.out, HasSubstr("INVALID_ARGUMENT"));
  EXPECT_THAT(r.out, HasSubstr("start.model_id"));
}

}  // namespace
