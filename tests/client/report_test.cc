// The replay report: world-frame geometry (SceneGeometry) and report.html, loaded in headless
// Chromium to check that the page renders the scene without console errors.
#include "client/report.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>

#include "core/motion/synth.h"
#include "core/planning/scene.h"
#include "tests/client/headless_chromium.h"
#include "tests/testing/temp_dir.h"

namespace {

using foresight::client::ReportInput;
using foresight::client::ReportTick;
using foresight::client::SceneGeometry;
using foresight::testing::Attribute;
using foresight::testing::TempDir;
using ::testing::HasSubstr;

foresight::planning::Scene TwoCups() {
  return foresight::planning::LoadScene(std::string(FORESIGHT_SOURCE_DIR) +
                                        "/scenes/pr2_two_cups.json");
}

Eigen::VectorXd RestPose() {
  const foresight::motion::SynthParams p;
  Eigen::VectorXd q(foresight::motion::kHumanDof);
  for (int d = 0; d < q.size(); ++d) q(d) = p.rest_mean[static_cast<size_t>(d)];
  return q;
}

// Ten ticks of a robot moving to the first goal, the person at rest, a growing voxel blob.
ReportInput SyntheticInput(const foresight::planning::Scene& scene) {
  ReportInput in;
  in.title = "synthetic report";
  in.grid.origin = Eigen::Vector3d(-0.6, -2.2, 0.3);
  in.grid.dims = Eigen::Vector3i(12, 12, 12);
  in.grid.voxel_size = 0.08;
  in.class_names = {"class_0", "class_1"};
  for (const auto& g : scene.goals) in.task_names.push_back(g.name);
  const Eigen::VectorXd goal = scene.goals[0].configuration;
  for (int i = 0; i < 10; ++i) {
    ReportTick t;
    t.tick = i + 1;
    t.time = 0.1 * i;
    t.pose = RestPose();
    t.robot = scene.start + (goal - scene.start) * (i / 9.0);
    t.best_trajectory.resize(7, 5);  // the PR2 arm
    for (int w = 0; w < 5; ++w) t.best_trajectory.col(w) = t.robot + (goal - t.robot) * (w / 4.0);
    t.best_task = 0;
    t.task_costs = {1.0 + i, i == 3 ? std::numeric_limits<double>::quiet_NaN() : 5.0 - 0.2 * i};
    t.class_probabilities = {1.0 - 0.1 * i, 0.1 * i};
    for (int v = 0; v < 10 * (i + 1); ++v) {
      t.voxels.emplace_back(
          static_cast<uint32_t>(2 + v % 8 + 12 * (2 + (v / 8) % 8) + 144 * (2 + v / 64)),
          static_cast<float>(0.1 + 0.009 * v));
    }
    t.latency = 0.01;
    in.ticks.push_back(std::move(t));
  }
  in.summary = {{"model", "synthetic"}, {"occupancy_threshold", 0.05}};
  return in;
}

std::string Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(SceneGeometry, ToolPositionOfAGoalIsWhereTheSceneSaysItIs) {
  const foresight::planning::Scene scene = TwoCups();
  const SceneGeometry g(scene);
  for (const auto& goal : scene.goals) {
    ASSERT_TRUE(goal.tool_position_W.has_value());
    EXPECT_LT((g.ToolPosition(goal.configuration) - *goal.tool_position_W).norm(), 0.01)
        << goal.name;
  }
  EXPECT_EQ(g.SphereCentres(scene.start).cols(),
            static_cast<Eigen::Index>(g.robot().spheres().size()));
  EXPECT_EQ(g.FrameOrigins(scene.start).cols(), 9);  // base, 7 joints, tip
  EXPECT_THROW((void)g.ToolPosition(Eigen::VectorXd::Zero(3)), std::invalid_argument);
}

TEST(SceneGeometry, ClearanceTurnsNegativeWhenThePersonIsMovedOntoTheRobot) {
  foresight::planning::Scene scene = TwoCups();
  const SceneGeometry apart(scene);
  const double before = apart.Clearance(scene.start, RestPose());
  // Shift the recording frame so the pelvis capsule's end lands on the first robot sphere.
  const Eigen::Vector3d pelvis = apart.HumanCapsules(RestPose())[0].a;
  const Eigen::Vector3d sphere = apart.SphereCentres(scene.start).col(0);
  scene.human_frame.x += sphere.x() - pelvis.x();
  scene.human_frame.y += sphere.y() - pelvis.y();
  scene.human_frame.z += sphere.z() - pelvis.z();
  const SceneGeometry together(scene);
  const double after = together.Clearance(scene.start, RestPose());
  EXPECT_LT(after, 0.0);
  EXPECT_GT(before, after);
  EXPECT_LT((together.HumanCapsules(RestPose())[0].a - sphere).norm(), 1e-9);
}

TEST(Report, RejectsTicksThatDoNotMatchTheInput) {
  const foresight::planning::Scene scene = TwoCups();
  const SceneGeometry g(scene);
  TempDir dir;
  ReportInput in = SyntheticInput(scene);
  in.ticks[2].voxels.emplace_back(12 * 12 * 12, 0.5f);
  EXPECT_THROW(foresight::client::WriteReport(in, g, dir.path()), std::invalid_argument);
  in = SyntheticInput(scene);
  in.ticks[1].task_costs.pop_back();
  EXPECT_THROW(foresight::client::WriteReport(in, g, dir.path()), std::invalid_argument);
}

TEST(Report, IsOneSelfContainedFile) {
  const foresight::planning::Scene scene = TwoCups();
  TempDir dir;
  foresight::client::WriteReport(SyntheticInput(scene), SceneGeometry(scene), dir.path());
  const std::string html = Slurp(dir.File("report.html"));
  EXPECT_THAT(html, HasSubstr("\"title\":\"synthetic report\""));
  EXPECT_THAT(html, ::testing::Not(HasSubstr("<script src")));
  EXPECT_THAT(html, ::testing::Not(HasSubstr("@FORESIGHT_")));
  if (std::string(foresight::client::EmbeddedThreeVersion()).empty()) {
    GTEST_SKIP() << "built without three.js (no npm)";
  }
  EXPECT_THAT(html, HasSubstr("REVISION"));
}

// Loads the report in headless Chromium (Debian package chromium) and reads what the page says
// it drew from the dumped DOM.
TEST(Report, RendersInHeadlessChromiumWithoutConsoleErrors) {
  if (!std::filesystem::exists(foresight::testing::kChromium))
    GTEST_SKIP() << "chromium not installed (scripts/install-deps.sh)";
  if (std::string(foresight::client::EmbeddedThreeVersion()).empty()) {
    GTEST_SKIP() << "built without three.js (no npm)";
  }
  const foresight::planning::Scene scene = TwoCups();
  const SceneGeometry geometry(scene);
  TempDir dir;
  const ReportInput in = SyntheticInput(scene);
  foresight::client::WriteReport(in, geometry, dir.path());
  const foresight::testing::ChromiumRun run =
      foresight::testing::DumpDom(dir.File("report.html"), dir.path());
  ASSERT_TRUE(run.ok) << run.log;
  const std::string& dom = run.dom;
  const std::string& log = run.log;
  ASSERT_FALSE(dom.empty()) << log;
  EXPECT_EQ(Attribute(dom, "body", "data-error"), "") << log;
  EXPECT_EQ(Attribute(dom, "html", "data-console-errors"), "0") << log;
  EXPECT_THAT(log, ::testing::Not(HasSubstr("Uncaught")));
  EXPECT_EQ(Attribute(dom, "body", "data-rendered"), "1") << log;
  EXPECT_EQ(Attribute(dom, "body", "data-ticks"), "10");
  // The first view is the tick with the most voxels (the last: 100).
  EXPECT_EQ(Attribute(dom, "body", "data-voxels"), "100");
  EXPECT_EQ(Attribute(dom, "body", "data-spheres"),
            std::to_string(geometry.robot().spheres().size()));
  EXPECT_EQ(Attribute(dom, "body", "data-capsules"),
            std::to_string(geometry.HumanCapsules(RestPose()).size()));
  const std::string painted = Attribute(dom, "body", "data-painted");
  ASSERT_FALSE(painted.empty());
  EXPECT_GT(std::stoi(painted), 5000) << "the canvas should show more than the background";
}

}  // namespace
