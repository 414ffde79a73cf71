// `foresight replay` (the real binary) against an in-process fake PlanningService: the protocol in
// both tick modes, the outputs, determinism, and the exit codes of bad input and failing servers.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "core/motion/synth.h"
#include "tests/client/fake_planning_server.h"
#include "tests/client/replay_testing.h"
#include "tests/testing/temp_dir.h"

namespace {

using foresight::testing::CliRun;
using foresight::testing::FakePlanningServer;
using foresight::testing::Foresight;
using foresight::testing::ReadJsonLines;
using foresight::testing::Slurp;
using foresight::testing::TempDir;
using foresight::testing::WithoutTiming;
using ::testing::HasSubstr;

// A tick log line without the fields that measure time (they differ between runs).
class ReplayTest : public ::testing::Test {
 protected:
  void SetUp() override {
    foresight::motion::SynthParams p;
    p.classes = 2;
    p.per_class = 1;
    p.seed = 7;
    foresight::motion::WriteSyntheticLibrary(foresight::motion::SynthesizeLibrary(p),
                                             dir_.File("lib"));
    motion_ = dir_.File("lib/raw/motion_000.csv");
    ASSERT_TRUE(std::ifstream(motion_).good());
  }

  std::string Args(const std::string& out, const std::string& extra = "") const {
    return "replay --server " + server_.address() + " --model fake --motion " + motion_ +
           " --scene " + FORESIGHT_SOURCE_DIR + "/scenes/pr2_two_cups.json --out " + out +
           " --tail 0.3 " + extra;
  }

  TempDir dir_;
  FakePlanningServer server_;
  std::string motion_;
};

TEST_F(ReplayTest, ClientTickedReplayIsDeterministicApartFromTiming) {
  const CliRun a = Foresight(Args(dir_.File("a"), "--speed max --seed 3"));
  ASSERT_EQ(a.exit_code, 0) << a.out;
  const CliRun b = Foresight(Args(dir_.File("b"), "--speed max --seed 3"));
  ASSERT_EQ(b.exit_code, 0) << b.out;
  EXPECT_THAT(a.out, HasSubstr("tick    1"));
  const std::vector<nlohmann::json> la = ReadJsonLines(dir_.File("a/ticks.jsonl"));
  const std::vector<nlohmann::json> lb = ReadJsonLines(dir_.File("b/ticks.jsonl"));
  ASSERT_GT(la.size(), 5u);
  ASSERT_EQ(la.size(), lb.size());
  bool timing_differs = false;
  for (size_t i = 0; i < la.size(); ++i) {
    EXPECT_EQ(WithoutTiming(la[i]), WithoutTiming(lb[i])) << "tick line " << i;
    timing_differs |= la[i]["tick"]["timings"] != lb[i]["tick"]["timings"];
  }
  EXPECT_TRUE(timing_differs) << "the comparison must have stripped something that varies";
  // Every pose of the motion is folded into exactly one tick, in order.
  const foresight::motion::Trajectory motion = foresight::motion::LoadRawFile(motion_, {});
  std::vector<double> times;
  for (const nlohmann::json& line : la) {
    for (const nlohmann::json& in : line["inputs"]) {
      if (in.contains("pose")) times.push_back(in["pose"]["time"].get<double>());
    }
  }
  ASSERT_EQ(static_cast<int>(times.size()), motion.size());
  for (int i = 0; i < motion.size(); ++i)
    EXPECT_DOUBLE_EQ(times[static_cast<size_t>(i)], motion.time(i));
  // Another seed gives other ticks (the seed reaches the server).
  ASSERT_EQ(Foresight(Args(dir_.File("c"), "--speed max --seed 4")).exit_code, 0);
  EXPECT_NE(WithoutTiming(ReadJsonLines(dir_.File("c/ticks.jsonl")).back()),
            WithoutTiming(la.back()));
}

TEST_F(ReplayTest, WritesSummaryAndReport) {
  const CliRun r = Foresight(Args(dir_.File("out"), "--speed max --quiet"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const nlohmann::json s = nlohmann::json::parse(Slurp(dir_.File("out/summary.json")));
  EXPECT_EQ(s["model"], "fake");
  EXPECT_EQ(s["scene"], "PR2TwoCups");
  EXPECT_EQ(s["seed"], 1);
  // The fake switches from task 0 to task 1 after 40 poses.
  EXPECT_EQ(s["task_chosen"], "cup2");
  EXPECT_EQ(s["task_switches"], 1);
  EXPECT_GT(s["switch_tick"].get<int>(), 1);
  EXPECT_LE(s["latency_ms"]["p50"].get<double>(), s["latency_ms"]["p99"].get<double>());
  EXPECT_TRUE(s["interference"]["min_clearance_m"].is_number());
  const std::string html = Slurp(dir_.File("out/report.html"));
  EXPECT_THAT(html, HasSubstr("\"ticks\":[{"));
  EXPECT_THAT(html, ::testing::Not(HasSubstr("<script src=")));
}

TEST_F(ReplayTest, TimedReplaySendsEveryPoseAndLogsEveryTick) {
  const CliRun r = Foresight(Args(dir_.File("t"), "--speed 1 --tick-period 0.1"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const foresight::motion::Trajectory motion = foresight::motion::LoadRawFile(motion_, {});
  EXPECT_EQ(server_.service().poses.load(), motion.size());
  const std::vector<nlohmann::json> lines = ReadJsonLines(dir_.File("t/ticks.jsonl"));
  ASSERT_GE(lines.size(), 2u);
  const nlohmann::json s = nlohmann::json::parse(Slurp(dir_.File("t/summary.json")));
  EXPECT_EQ(s["ticks"].get<size_t>(), lines.size());
  EXPECT_EQ(lines.back()["tick"]["poses_received"], std::to_string(motion.size()));
}

TEST_F(ReplayTest, CompoundFileTrajectoryIsPlayable) {
  const std::string compound = dir_.File("lib/compound/compound_1.csv");
  const CliRun r =
      Foresight("replay --server " + server_.address() + " --model fake --motion " + compound +
                " --trajectory 0 --speed max --quiet --no-report --out " + dir_.File("c"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_EQ(server_.service().poses.load(), 100);
  const CliRun bad = Foresight("replay --server " + server_.address() + " --model fake --motion " +
                               compound + " --trajectory 5 --speed max --out " + dir_.File("d"));
  EXPECT_EQ(bad.exit_code, 1) << bad.out;
  EXPECT_THAT(bad.out, HasSubstr("--trajectory 5"));
}

TEST_F(ReplayTest, MissingOrMalformedMotionFileExitsOne) {
  const CliRun missing =
      Foresight("replay --server " + server_.address() + " --model fake --motion " +
                dir_.File("nope.csv") + " --out " + dir_.File("m"));
  EXPECT_EQ(missing.exit_code, 1) << missing.out;
  EXPECT_THAT(missing.out, HasSubstr("nope.csv: cannot open the motion file"));
  const std::string bad = dir_.Write("bad.csv", "t,dt,PelvisTransX\n0,0,1\n");
  const CliRun malformed = Foresight("replay --server " + server_.address() +
                                     " --model fake --motion " + bad + " --out " + dir_.File("m2"));
  EXPECT_EQ(malformed.exit_code, 1) << malformed.out;
  EXPECT_THAT(malformed.out, HasSubstr("motion file:"));
  EXPECT_THAT(malformed.out, HasSubstr("PelvisTransY"));
  EXPECT_EQ(server_.service().sessions.load(), 0) << "bad input must not reach the server";
}

TEST_F(ReplayTest, ServerErrorPrintsStatusAndFieldViolations) {
  const std::string args = Args(dir_.File("e"), "--speed max");
  const CliRun r =
      Foresight(std::string(args).replace(args.find("--model fake"), 12, "--model nope"));
  EXPECT_EQ(r.exit_code, 4) << r.out;
  EXPECT_THAT(r.out, HasSubstr("INVALID_ARGUMENT: unknown model"));
  EXPECT_THAT(r.out, HasSubstr("start.model_id: unknown model 'nope'"));
  EXPECT_EQ(server_.service().sessions.load(), 1) << "INVALID_ARGUMENT is not retried";
}

TEST_F(ReplayTest, UnavailableIsRetriedWithBackoff) {
  server_.service().unavailable_first = 2;
  const CliRun r =
      Foresight(Args(dir_.File("u"), "--speed max --quiet --no-report --backoff 0.01"));
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("try 2/5"));
  EXPECT_THAT(r.out, HasSubstr("try 3/5"));
  EXPECT_EQ(server_.service().sessions.load(), 3);
}

TEST_F(ReplayTest, UnreachableServerExitsThreeAfterBoundedTries) {
  // A port nobody listens on: bind one, then let it go.
  int port = 0;
  {
    grpc::ServerBuilder b;
    foresight::testing::FakePlanningService idle;
    b.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    b.RegisterService(&idle);
    b.BuildAndStart()->Shutdown();
  }
  const std::string args = Args(dir_.File("x"), "--speed max --tries 3 --backoff 0.01");
  const CliRun r = Foresight(std::string(args).replace(
      args.find(server_.address()), server_.address().size(), "127.0.0.1:" + std::to_string(port)));
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_THAT(r.out, HasSubstr("unavailable after 3 tries"));
  EXPECT_THAT(r.out, HasSubstr("UNAVAILABLE"));
}

TEST(ReplayHelp, DocumentsTheExitCodes) {
  const CliRun r = Foresight("replay --help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_THAT(r.out, HasSubstr("3 server unreachable"));
  EXPECT_THAT(r.out, HasSubstr("4 the server refused"));
  EXPECT_THAT(r.out, HasSubstr("--speed"));
}

}  // namespace
