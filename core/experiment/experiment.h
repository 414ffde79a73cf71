#pragma once

// The two experiments of Mainprice & Berenson, IROS 2013 (Table I: interference of naive vs
// predicted planning; Fig. 9: the task-switch step), run on the online loop
// (session::PlanningSession). How each chooses its goals, held-out motions and starts, and what it
// measures: docs/experiments.md.
#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/model/training.h"
#include "core/motion/library.h"
#include "core/planning/replanner.h"
#include "core/session/session.h"

namespace foresight::experiment {

// Progress of an experiment: `done` of `total` units finished, `what` names the stage.
using ExperimentProgress = std::function<void(int done, int total, const std::string& what)>;

// Training settings of the experiments' motion models: 20 components (the paper's), the sample
// index as the time feature, 0.05 m voxels sampled every 0.02 m (the authors' values), the hand
// padded to a 0.15 m radius as the authors' swept volumes were, and absolute postures for the
// classifier, as the authors' scores (docs/results.md, "Experiment training settings"; set
// training.classifier.relative_dofs = model::DefaultRelativeDofs() for the served model's).
[[nodiscard]] model::TrainingParams DefaultTraining();

// Planner settings of the experiments: 64 waypoints and 50 STOMP iterations per tick (the
// paper's), a tick of 0.25 s and a 3 s nominal motion, so that the 20 ticks (5 s) leave room
// for a detour before the robot must be at its goal.
[[nodiscard]] planning::ReplannerParams DefaultPlanner();

// Settings shared by both experiments.
struct CommonParams {
  model::TrainingParams training = DefaultTraining();    // motion model (trained without held-out)
  planning::ReplannerParams planner = DefaultPlanner();  // mode and seed are set per run
  int steps = 20;                                        // replanning ticks per run, >= 1
  int held_out = 5;   // held-out motions (interference: total; switch: per cup class)
  uint64_t seed = 1;  // base seed of the planner noise (runs mix it with their index)
  double frame_period = 1.0 / 30.0;  // s per sample when the library is index-timed (> 0)
  int threads = 2;                   // independent sessions run concurrently, >= 1
  // Calibrate the classifier's posterior on the training library (model::CalibrateClassifier),
  // as every served model is; overrides training.classifier.calibrate. Uncalibrated, a wrong
  // class can reach p = 1 - 1e-14 after a few postures and the predicted occupancy then holds
  // none of the true class's volume (docs/results.md, "Calibration in the experiments").
  bool calibrate = true;
};

struct InterferenceParams {
  CommonParams common;
  int runs = 10;      // planner seeds per held-out motion and mode, >= 1
  int substeps = 10;  // samples of the executed motion per tick for the integral, >= 1
  // Height of the reach-region goals above the top of each class's final hand (its mean final
  // hand position + the hand radius), m: two voxels; < 0: only the scene's goals are candidates.
  double reach_goal_clearance = 0.10;
  std::string goal;  // candidate goal the robot reaches for; empty = chosen as the header says
};

// One run (one held-out motion, one seed) in both modes.
struct InterferenceRun {
  int trajectory = 0;  // index into InterferenceResult::trajectories
  int run = 0;
  uint64_t seed = 0;            // planner seed of both modes
  double naive_cost = 0.0;      // interference integral of the executed motion, naive mode
  double predicted_cost = 0.0;  // same, predicted mode
  bool naive_reached = false;   // the robot is at its goal after the last tick
  bool predicted_reached = false;
  double naive_distance = 0.0;  // joint-space distance from the goal at the end, rad
  double predicted_distance = 0.0;
  int naive_arrival = -1;  // first tick (1-based) that ended at the goal; -1 = none
  int predicted_arrival = -1;
};

// One held-out motion: what was selected and the spread of its runs.
struct InterferenceTrajectory {
  std::string name;     // "<class name>/<source>"
  int class_index = 0;  // its class in the library (and the model)
  std::string class_name;
  double conflict = 0.0;  // interference integral of the selection's naive path with its volume
  double naive_mean = 0.0, naive_sd = 0.0, naive_min = 0.0, naive_max = 0.0;
  double predicted_mean = 0.0, predicted_sd = 0.0, predicted_min = 0.0, predicted_max = 0.0;
  double ratio = 0.0;         // predicted_mean / naive_mean (0 when naive_mean is 0)
  bool reached_goal = false;  // every run of both modes reached the goal
  int final_class = -1;       // argmax of the final posterior (the evaluation field's class)
  std::string final_class_name;
};

struct InterferenceResult {
  std::string scene;
  std::string goal;  // the robot's task (a candidate goal's name)
  // DoF the trained classifier takes relative to the motion's first posture (empty: absolute
  // postures), as the model was trained (CommonParams::training.classifier.relative_dofs).
  std::vector<int> relative_dofs;
  Eigen::VectorXd goal_configuration;  // its goal, rad
  int eligible = 0;                    // motions eligible for that goal
  int conflicting = 0;                 // of which conflict with its naive path
  std::vector<InterferenceTrajectory> trajectories;
  std::vector<InterferenceRun> runs;  // trajectory-major, then run
  double mean_naive = 0.0;            // over every run
  double mean_predicted = 0.0;
  double mean_ratio = 0.0;  // mean of the per-trajectory ratios
  bool all_reached = false;
  double seconds = 0.0;  // wall time
};

// Runs the interference experiment on `library` in `world`. Throws std::invalid_argument for
// invalid params, an unknown goal, a library the model cannot be trained on, or a scene where
// fewer than `held_out` motions conflict with the robot's path.
[[nodiscard]] InterferenceResult RunInterference(
    const motion::MotionLibrary& library,
    const std::shared_ptr<const session::PlanningWorld>& world, const InterferenceParams& params,
    const ExperimentProgress& progress = nullptr);

struct SwitchParams {
  CommonParams common;
  double approach = 0.3;  // least share of the naive path to the person's cup done, [0, 1)
  // The robot starts where the person's cup is nearer (joint-space distance) than every other cup
  // by at least this, rad (>= 0): the first such point of its naive path from `approach` on.
  double start_margin = 0.5;
  // Largest horizontal distance of a cup class's mean final hand position to the cup, m (> 0):
  // about a hand length (0.21 m wrist to fingertip), so a hand closing on the cup counts.
  double max_cup_distance = 0.2;
  // Class reaching each scene goal, in goal order, by name or 0-based index; empty = the nearest
  // class as the header says (max_cup_distance is then not checked).
  std::vector<std::string> cup_classes;
};

// A class reaching a cup.
struct CupClass {
  std::string goal;     // scene goal (cup)
  int class_index = 0;  // library class
  std::string class_name;
  double distance = 0.0;      // horizontal distance of its mean final hand position to the cup, m
  double start_share = 0.0;   // share of the naive path to the cup at which the robot starts
  double start_margin = 0.0;  // there, distance to the nearest other cup minus to this one, rad
};

// One held-out motion in one mode.
struct SwitchRun {
  std::string trajectory;  // "<class name>/<source>"
  int cup = 0;             // index into SwitchResult::cups: the cup the person reaches for
  planning::InterferenceMode mode = planning::InterferenceMode::kPredicted;
  int switch_step = -1;  // 1-based; -1 = never settles on the other cup
  int first_task = -1;   // winner of the first tick (task index)
  // rows = tasks, cols = steps: each task's plan cost per tick.
  Eigen::MatrixXd costs;
  // rows = tasks, cols = steps: the interference term of that cost (0 throughout when the field
  // is empty).
  Eigen::MatrixXd interference;
  // rows = model classes, cols = steps: the class posterior the tick's occupancy was built from
  // (uniform before the first posture); each column sums to 1.
  Eigen::MatrixXd posteriors;
  std::vector<int> winners;  // per tick, task index (-1 = no valid plan)
  int arrived_task = -1;     // task whose goal the robot is at after the last tick; -1 = none
  int arrival_step = -1;     // first tick (1-based) that ended at the winner's goal; -1 = never
};

struct SwitchResult {
  std::string scene;
  std::vector<std::string> tasks;    // task names (scene goals) in task order
  std::vector<CupClass> cups;        // in task order
  std::vector<std::string> classes;  // model class names, in model class order
  std::vector<int> relative_dofs;    // as InterferenceResult::relative_dofs
  // rows = tasks, cols = classes: robot interference points at the task's goal configuration
  // that lie in the class's swept volume, i.e. the predicted occupancy a robot at that goal
  // carries per unit of the class's posterior and per waypoint (which classes' predicted
  // volumes hold each cup).
  Eigen::MatrixXd goal_occupancy;
  std::vector<SwitchRun> runs;  // per held-out motion: current, then predicted
  double seconds = 0.0;
};

// Runs the task-switch experiment. Throws std::invalid_argument for invalid params, a scene
// with fewer than two goals or goals without a tool position, no class near a cup, an unknown
// class in cup_classes or one entry per goal missing, two cups reached by the same class, or a
// class with too few motions to hold out.
[[nodiscard]] SwitchResult RunSwitch(const motion::MotionLibrary& library,
                                     std::shared_ptr<const session::PlanningWorld> world,
                                     const SwitchParams& params,
                                     const ExperimentProgress& progress = nullptr);

}  // namespace foresight::experiment
