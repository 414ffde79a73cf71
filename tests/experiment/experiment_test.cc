#include "core/experiment/experiment.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/experiment/report.h"
#include "core/model/training.h"
#include "core/motion/synth.h"
#include "core/motion/trajectory.h"
#include "core/planning/scene.h"
#include "tests/testing/run_command.h"
#include "tests/testing/temp_dir.h"

namespace foresight::experiment {
namespace {

std::string ScenePath(const std::string& name) {
  return std::string(FORESIGHT_SOURCE_DIR) + "/scenes/" + name;
}

// A small synthetic library; the worlds of the paper's two scenes.
struct Fixture {
  motion::MotionLibrary library;
  std::shared_ptr<const session::PlanningWorld> beside;
  std::shared_ptr<const session::PlanningWorld> facing;
};

const Fixture& Shared() {
  static const Fixture* fixture = [] {
    auto f = new Fixture;
    motion::SynthParams sp;
    sp.classes = 6;
    sp.per_class = 4;
    sp.seed = 3;
    f->library = motion::SynthesizeLibrary(sp);
    f->beside = session::BuildPlanningWorld(planning::LoadScene(ScenePath("pr2_two_cups.json")));
    f->facing =
        session::BuildPlanningWorld(planning::LoadScene(ScenePath("pr2_two_cups_facing.json")));
    return f;
  }();
  return *fixture;
}

// Small model and planner: a few seconds for every test together.
CommonParams SmallCommon() {
  CommonParams p;
  p.training.gmm.components = 3;
  p.planner.stomp.waypoints = 24;
  p.planner.stomp.iterations = 10;
  p.planner.stomp.duration = 1.5;
  p.planner.tick_duration = 0.25;
  p.steps = 8;
  p.held_out = 2;
  p.seed = 5;
  return p;
}

InterferenceParams SmallInterference() {
  InterferenceParams p;
  p.common = SmallCommon();
  // The predicted robot detours around the (calibrated, early still spread) occupancy: give it
  // time to arrive after the 1.5 s nominal motion.
  p.common.steps = 12;
  p.runs = 2;
  p.substeps = 4;
  return p;
}

SwitchParams SmallSwitch() {
  SwitchParams p;
  p.common = SmallCommon();
  p.common.held_out = 1;
  // The synthetic goals are not laid out on the scene's cups: name the classes.
  p.cup_classes = {"class_0", "class_5"};
  return p;
}

const InterferenceResult& Interference() {
  static const InterferenceResult r =
      RunInterference(Shared().library, Shared().beside, SmallInterference());
  return r;
}

const SwitchResult& Switch() {
  static const SwitchResult r = RunSwitch(Shared().library, Shared().facing, SmallSwitch());
  return r;
}

std::vector<std::string> HeaderColumns(const std::string& csv) {
  std::vector<std::string> columns;
  std::istringstream line(csv.substr(0, csv.find('\n')));
  std::string c;
  while (std::getline(line, c, ',')) columns.push_back(c);
  return columns;
}

void ExpectColumns(const std::string& csv, const std::vector<std::string>& wanted) {
  const std::vector<std::string> columns = HeaderColumns(csv);
  for (const std::string& w : wanted) {
    EXPECT_NE(std::find(columns.begin(), columns.end(), w), columns.end())
        << "column " << w << " missing from: " << csv.substr(0, csv.find('\n'));
  }
}

int Lines(const std::string& s) { return static_cast<int>(std::count(s.begin(), s.end(), '\n')); }

// The number after `key="` in `element`.
double Attribute(const std::string& element, const std::string& key) {
  const size_t at = element.find(key + "=\"");
  return at == std::string::npos ? std::nan("") : std::stod(element.substr(at + key.size() + 2));
}

// The legend swatches (4 px lines) sit between the title and the topmost grid line, inside the
// picture: the legend covers no data and is not cut off.
void ExpectLegendOutsideThePlot(const std::string& svg, int entries) {
  const double width = Attribute(svg.substr(0, svg.find('>')), "width");
  double plot_top = std::numeric_limits<double>::infinity();
  std::vector<std::string> swatches;
  for (size_t at = svg.find("<line"); at != std::string::npos; at = svg.find("<line", at + 1)) {
    const std::string line = svg.substr(at, svg.find('>', at) - at);
    if (line.find("stroke=\"#ddd\"") != std::string::npos) {
      plot_top = std::min(plot_top, Attribute(line, "y1"));
    }
    if (line.find("stroke-width=\"4\"") != std::string::npos) swatches.push_back(line);
  }
  ASSERT_EQ(static_cast<int>(swatches.size()), entries);
  for (const std::string& s : swatches) {
    EXPECT_GT(Attribute(s, "y1"), 24.0) << s;  // below the title
    EXPECT_LT(Attribute(s, "y1"), plot_top - 8.0) << s;
    EXPECT_GE(Attribute(s, "x1"), 0.0) << s;
    // The swatch and ~7 px per character of its label fit the picture.
    const size_t text = svg.find("<text", svg.find(s));
    const size_t begin = svg.find('>', text) + 1;
    const double label = static_cast<double>(svg.find('<', begin) - begin);
    EXPECT_LE(Attribute(s, "x2") + 5.0 + 7.0 * label, width) << s;
  }
}

TEST(Interference, EveryRunReachesItsGoalAndPredictionInterferesLess) {
  const InterferenceResult& r = Interference();
  ASSERT_EQ(r.trajectories.size(), 2u);
  ASSERT_EQ(r.runs.size(), 4u);
  EXPECT_GE(r.conflicting, 2);
  for (const InterferenceRun& run : r.runs) {
    EXPECT_TRUE(run.naive_reached) << "run " << run.run << " of motion " << run.trajectory;
    EXPECT_TRUE(run.predicted_reached)
        << "run " << run.run << " of motion " << run.trajectory << " arrival "
        << run.predicted_arrival << " distance " << run.predicted_distance;
  }
  EXPECT_TRUE(r.all_reached);
  // The selection guarantees the naive robot crosses the person's motion.
  EXPECT_GT(r.mean_naive, 0.0);
  EXPECT_LT(r.mean_predicted, r.mean_naive);
  for (const InterferenceTrajectory& t : r.trajectories) {
    EXPECT_GT(t.conflict, 0.0) << t.name;
    EXPECT_LE(t.naive_min, t.naive_mean);
    EXPECT_GE(t.naive_max, t.naive_mean);
  }
}

TEST(Interference, CsvHasTheColumnsAndOneRowPerMotion) {
  const InterferenceResult& r = Interference();
  std::ostringstream csv, runs, md, svg;
  WriteInterferenceCsv(r, csv);
  WriteInterferenceRunsCsv(r, runs);
  WriteInterferenceMarkdown(r, "t", md);
  WriteInterferenceSvg(r, "t", svg);
  ExpectColumns(csv.str(), {"trajectory", "naive_cost", "predicted_cost", "reached_goal", "ratio",
                            "naive_sd", "predicted_sd"});
  EXPECT_EQ(Lines(csv.str()), 1 + 2);
  ExpectColumns(runs.str(), {"trajectory", "run", "seed", "naive_cost", "predicted_cost"});
  EXPECT_EQ(Lines(runs.str()), 1 + 4);
  EXPECT_NE(md.str().find("| held-out motion"), std::string::npos);
  EXPECT_EQ(svg.str().rfind("<svg", 0), 0u);
  EXPECT_NE(svg.str().find("</svg>"), std::string::npos);
  ExpectLegendOutsideThePlot(svg.str(), 2);
}

TEST(Interference, DeterministicForASeed) {
  const InterferenceResult again =
      RunInterference(Shared().library, Shared().beside, SmallInterference());
  const InterferenceResult& r = Interference();
  ASSERT_EQ(again.runs.size(), r.runs.size());
  for (size_t i = 0; i < r.runs.size(); ++i) {
    EXPECT_EQ(again.runs[i].naive_cost, r.runs[i].naive_cost) << i;
    EXPECT_EQ(again.runs[i].predicted_cost, r.runs[i].predicted_cost) << i;
    EXPECT_EQ(again.runs[i].seed, r.runs[i].seed) << i;
  }
  EXPECT_EQ(again.goal, r.goal);
}

TEST(Interference, RejectsBadInput) {
  InterferenceParams unknown_goal = SmallInterference();
  unknown_goal.goal = "teapot";
  EXPECT_THROW((void)RunInterference(Shared().library, Shared().beside, unknown_goal),
               std::invalid_argument);
  InterferenceParams no_runs = SmallInterference();
  no_runs.runs = 0;
  EXPECT_THROW((void)RunInterference(Shared().library, Shared().beside, no_runs),
               std::invalid_argument);
  InterferenceParams bad_period = SmallInterference();
  bad_period.common.frame_period = -1.0;
  EXPECT_THROW((void)RunInterference(Shared().library, Shared().beside, bad_period),
               std::invalid_argument);
  InterferenceParams too_many = SmallInterference();
  too_many.common.held_out = 1000;
  EXPECT_THROW((void)RunInterference(Shared().library, Shared().beside, too_many),
               std::invalid_argument);
  motion::MotionLibrary one_class = Shared().library;
  one_class.classes.resize(1);
  EXPECT_THROW((void)RunInterference(one_class, Shared().beside, SmallInterference()),
               std::invalid_argument);
  EXPECT_THROW((void)RunInterference(Shared().library, nullptr, SmallInterference()),
               std::invalid_argument);
}

TEST(Switch, OneRowPerMotionAndModeWithValidSteps) {
  const SwitchResult& r = Switch();
  ASSERT_EQ(r.cups.size(), 2u);
  EXPECT_EQ(r.cups[0].class_name, "class_0");
  ASSERT_EQ(r.runs.size(), 4u);  // 2 cup classes x 1 held-out motion x 2 modes
  for (size_t i = 0; i < r.runs.size(); ++i) {
    const SwitchRun& run = r.runs[i];
    EXPECT_EQ(run.mode, i % 2 == 0 ? planning::InterferenceMode::kCurrent
                                   : planning::InterferenceMode::kPredicted);
    EXPECT_GE(run.switch_step, -1);
    EXPECT_LE(run.switch_step, 8);
    EXPECT_NE(run.switch_step, 0);
    ASSERT_EQ(run.costs.rows(), 2);
    ASSERT_EQ(run.costs.cols(), 8);
    ASSERT_EQ(run.winners.size(), 8u);
    // Once switched, the robot keeps to the other cup.
    if (run.switch_step > 0) {
      for (size_t s = static_cast<size_t>(run.switch_step - 1); s < run.winners.size(); ++s) {
        EXPECT_NE(run.winners[s], run.cup);
      }
    }
  }
  std::ostringstream csv, steps, md, svg;
  WriteSwitchCsv(r, csv);
  WriteSwitchStepsCsv(r, steps);
  WriteSwitchMarkdown(r, "t", md);
  WriteSwitchSvg(r, "t", svg);
  ExpectColumns(csv.str(), {"trajectory", "mode", "switch_step", "cup", "class"});
  EXPECT_EQ(Lines(csv.str()), 1 + 4);
  EXPECT_NE(csv.str().find(",current,"), std::string::npos);
  EXPECT_NE(csv.str().find(",predicted,"), std::string::npos);
  ExpectColumns(steps.str(), {"trajectory", "mode", "step", "cost_cup1", "cost_cup2", "winner"});
  EXPECT_EQ(Lines(steps.str()), 1 + 4 * 8);
  EXPECT_NE(svg.str().find("</svg>"), std::string::npos);
  ExpectLegendOutsideThePlot(svg.str(), 4);
}

TEST(Switch, RecordsThePosteriorAndInterferenceEachTickPlannedWith) {
  const SwitchResult& r = Switch();
  const Eigen::Index classes = static_cast<Eigen::Index>(Shared().library.classes.size());
  ASSERT_EQ(static_cast<Eigen::Index>(r.classes.size()), classes);
  ASSERT_EQ(r.goal_occupancy.rows(), 2);
  ASSERT_EQ(r.goal_occupancy.cols(), classes);
  for (Eigen::Index i = 0; i < r.goal_occupancy.size(); ++i) {
    // A count of robot points inside a volume.
    const double v = r.goal_occupancy.data()[i];
    EXPECT_GE(v, 0.0);
    EXPECT_EQ(v, std::round(v));
  }
  for (const SwitchRun& run : r.runs) {
    ASSERT_EQ(run.posteriors.rows(), classes);
    ASSERT_EQ(run.posteriors.cols(), run.costs.cols());
    ASSERT_EQ(run.interference.rows(), run.costs.rows());
    ASSERT_EQ(run.interference.cols(), run.costs.cols());
    for (Eigen::Index i = 0; i < run.costs.cols(); ++i) {
      EXPECT_NEAR(run.posteriors.col(i).sum(), 1.0, 1e-6) << run.trajectory << " step " << i;
      EXPECT_GE(run.posteriors.col(i).minCoeff(), 0.0);
      for (Eigen::Index k = 0; k < run.costs.rows(); ++k) {
        const double interference = run.interference(k, i);
        EXPECT_GE(interference, 0.0);
        // The other terms of the cost are not negative.
        EXPECT_LE(interference, run.costs(k, i) + 1e-9);
        if (run.mode == planning::InterferenceMode::kCurrent) {
          // The body voxels hold occupancy 1: a count of robot points.
          EXPECT_NEAR(interference, std::round(interference), 1e-6);
        } else {
          // Every plan ends at its goal, where the predicted field is sum_m p_m on the volumes.
          const double at_goal = r.goal_occupancy.row(k).dot(run.posteriors.col(i));
          EXPECT_GE(interference, at_goal - 1e-4 * (1.0 + at_goal))
              << run.trajectory << " task " << k << " step " << i;
        }
      }
    }
  }
  std::ostringstream steps, md;
  WriteSwitchStepsCsv(r, steps);
  WriteSwitchMarkdown(r, "t", md);
  ExpectColumns(steps.str(), {"interference_cup1", "interference_cup2", "p_class_0", "p_class_5"});
  EXPECT_NE(md.str().find("inside each class's swept volume"), std::string::npos);
}

TEST(Switch, OnlyAbsoluteFeaturesTakeWhereThePersonStandsAsEvidence) {
  // class_5 recorded 0.25 m further along x: a standing place, not a motion. The served
  // model's features (pelvis translation relative to the first posture) cannot see it, so the
  // posterior every tick plans with is the unshifted library's; the experiments' default
  // absolute features (the paper's) see it.
  motion::MotionLibrary shifted = Shared().library;
  for (motion::Trajectory& t : shifted.classes[5].trajectories) {
    t.q.row(static_cast<int>(motion::HumanDof::kPelvisTransX)).array() += 0.25;
  }
  SwitchParams relative_params = SmallSwitch();
  relative_params.common.training.classifier.relative_dofs = model::DefaultRelativeDofs();
  const SwitchResult relative = RunSwitch(Shared().library, Shared().facing, relative_params);
  const SwitchResult relative_shifted = RunSwitch(shifted, Shared().facing, relative_params);
  const SwitchResult& absolute = Switch();  // the experiments' default, as the paper
  const SwitchResult absolute_shifted = RunSwitch(shifted, Shared().facing, SmallSwitch());
  EXPECT_EQ(relative.relative_dofs, model::DefaultRelativeDofs());
  EXPECT_TRUE(absolute.relative_dofs.empty());
  ASSERT_EQ(relative_shifted.runs.size(), relative.runs.size());
  ASSERT_EQ(absolute_shifted.runs.size(), absolute.runs.size());
  double relative_change = 0.0, absolute_change = 0.0;
  for (size_t i = 0; i < relative.runs.size(); ++i) {
    relative_change = std::max(
        relative_change,
        (relative_shifted.runs[i].posteriors - relative.runs[i].posteriors).cwiseAbs().maxCoeff());
    absolute_change = std::max(
        absolute_change,
        (absolute_shifted.runs[i].posteriors - absolute.runs[i].posteriors).cwiseAbs().maxCoeff());
  }
  EXPECT_LT(relative_change, 1e-6);
  EXPECT_GT(absolute_change, 0.05);
  std::ostringstream relative_md, absolute_md;
  WriteSwitchMarkdown(relative, "t", relative_md);
  WriteSwitchMarkdown(absolute, "t", absolute_md);
  EXPECT_NE(
      relative_md.str().find("PelvisTransX, PelvisTransY, PelvisTransZ relative to the motion"),
      std::string::npos)
      << relative_md.str();
  EXPECT_NE(absolute_md.str().find("absolute postures"), std::string::npos) << absolute_md.str();
}

TEST(Switch, TheRobotFirstGoesForThePersonsCupAndCanStillLeaveIt) {
  const SwitchResult& r = Switch();
  for (const SwitchRun& run : r.runs) {
    if (run.mode != planning::InterferenceMode::kCurrent) continue;
    // The start is nearer the person's cup: with the person at rest the length term decides.
    EXPECT_EQ(run.first_task, run.cup) << run.trajectory;
  }
  // A margin no point of the path offers is an error, not a silent coin flip.
  SwitchParams far = SmallSwitch();
  far.start_margin = 100.0;
  try {
    (void)RunSwitch(Shared().library, Shared().facing, far);
    ADD_FAILURE() << "an unreachable start margin was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("start_margin"), std::string::npos) << e.what();
  }
}

TEST(Switch, DeterministicForASeed) {
  const SwitchResult again = RunSwitch(Shared().library, Shared().facing, SmallSwitch());
  const SwitchResult& r = Switch();
  ASSERT_EQ(again.runs.size(), r.runs.size());
  for (size_t i = 0; i < r.runs.size(); ++i) {
    // Every tick is planned now (no stop at the goal): every cost is there and equal.
    ASSERT_EQ(again.runs[i].costs.cols(), r.runs[i].costs.cols());
    EXPECT_TRUE(r.runs[i].costs.allFinite()) << i;
    EXPECT_EQ(again.runs[i].costs, r.runs[i].costs) << i;
    EXPECT_EQ(again.runs[i].winners, r.runs[i].winners) << i;
    EXPECT_EQ(again.runs[i].switch_step, r.runs[i].switch_step) << i;
  }
}

TEST(Switch, RejectsBadInput) {
  SwitchParams unknown = SmallSwitch();
  unknown.cup_classes = {"class_0", "class_99"};
  try {
    (void)RunSwitch(Shared().library, Shared().facing, unknown);
    ADD_FAILURE() << "an unknown class was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("unknown class 'class_99'"), std::string::npos)
        << e.what();
  }
  SwitchParams same = SmallSwitch();
  same.cup_classes = {"class_1", "1"};
  EXPECT_THROW((void)RunSwitch(Shared().library, Shared().facing, same), std::invalid_argument);
  SwitchParams one = SmallSwitch();
  one.cup_classes = {"class_1"};
  EXPECT_THROW((void)RunSwitch(Shared().library, Shared().facing, one), std::invalid_argument);
  SwitchParams margin = SmallSwitch();
  margin.start_margin = -0.1;
  EXPECT_THROW((void)RunSwitch(Shared().library, Shared().facing, margin), std::invalid_argument);
  SwitchParams approach = SmallSwitch();
  approach.approach = 1.0;
  EXPECT_THROW((void)RunSwitch(Shared().library, Shared().facing, approach), std::invalid_argument);
  // Without names, a cup no class reaches within a millimetre is an error naming the distances.
  SwitchParams far = SmallSwitch();
  far.cup_classes.clear();
  far.max_cup_distance = 1e-3;
  try {
    (void)RunSwitch(Shared().library, Shared().facing, far);
    ADD_FAILURE() << "a cup no class reaches was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("no class reaches goal"), std::string::npos) << e.what();
  }
}

using CliRun = testing::CommandRun;

CliRun Foresight(const std::string& args) {
  return testing::RunCommand(std::string(FORESIGHT_CLI) + " " + args);
}

TEST(ExperimentCli, BadInputGivesAClearErrorAndExitCode) {
  const testing::TempDir dir;
  const CliRun missing = Foresight("experiment interference --library " + dir.File("nowhere") +
                                   " --out " + dir.File("out"));
  EXPECT_EQ(missing.exit_code, 2) << missing.out;
  EXPECT_NE(missing.out.find("nowhere"), std::string::npos) << missing.out;
  const CliRun bad_number =
      Foresight("experiment switch --synthetic --steps zero --out " + dir.File("out"));
  EXPECT_EQ(bad_number.exit_code, 2) << bad_number.out;
  const CliRun negative =
      Foresight("experiment interference --synthetic --runs -3 --out " + dir.File("out"));
  EXPECT_EQ(negative.exit_code, 2) << negative.out;
  // A library that is not one: a data error (1), named.
  (void)dir.Write("empty/readme.txt", "not a library");
  const CliRun empty = Foresight("experiment interference --library " + dir.File("empty") +
                                 " --out " + dir.File("out"));
  EXPECT_EQ(empty.exit_code, 1) << empty.out;
  EXPECT_NE(empty.out.find("error: "), std::string::npos) << empty.out;
  // An unknown class name.
  motion::SynthParams sp;
  sp.classes = 2;
  sp.per_class = 4;
  motion::WriteSyntheticLibrary(motion::SynthesizeLibrary(sp), dir.File("lib"));
  const CliRun unknown =
      Foresight("experiment switch --library " + dir.File("lib/compound") +
                " --cup-class class_0 --cup-class teapot --out " + dir.File("out"));
  EXPECT_EQ(unknown.exit_code, 1) << unknown.out;
  EXPECT_NE(unknown.out.find("unknown class 'teapot'"), std::string::npos) << unknown.out;
  // The classifier's features: absolute postures (the paper's) unless --relative; the report
  // says which.
  const std::string tiny = "experiment switch --library " + dir.File("lib/compound") +
                           " --cup-class class_0 --cup-class class_1 --held-out 1 --components 2"
                           " --waypoints 16 --iterations 3 --steps 3 --out ";
  const CliRun absolute = Foresight(tiny + dir.File("absolute"));
  ASSERT_EQ(absolute.exit_code, 0) << absolute.out;
  EXPECT_NE(absolute.out.find("Classifier features: absolute postures"), std::string::npos)
      << absolute.out;
  const CliRun relative = Foresight(tiny + dir.File("relative") + " --relative");
  ASSERT_EQ(relative.exit_code, 0) << relative.out;
  EXPECT_NE(relative.out.find("PelvisTransZ relative to the motion's first"), std::string::npos)
      << relative.out;
  EXPECT_TRUE(std::filesystem::exists(dir.File("relative/switch.md")));
  const CliRun help = Foresight("experiment interference --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("--runs"), std::string::npos) << help.out;
  EXPECT_NE(help.out.find("--relative"), std::string::npos) << help.out;
}

}  // namespace
}  // namespace foresight::experiment
