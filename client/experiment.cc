// `foresight experiment interference` and `foresight experiment switch`: the paper's Table I and
// Fig. 9 (core/experiment/experiment.h says how each is set up).
#include "core/experiment/experiment.h"

#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iomanip>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <string>

#include "client/command.h"
#include "client/output.h"
#include "client/progress.h"
#include "client/robot_path.h"
#include "client/summary.h"
#include "core/experiment/report.h"
#include "core/motion/library.h"
#include "core/motion/synth.h"
#include "core/planning/scene.h"

namespace foresight::client {
namespace {

struct ExperimentOptions {
  std::string robot_path;  // --robot-path
  std::string library;
  bool synthetic = false;
  bool uncalibrated = false;
  bool relative = false;
  uint64_t synth_seed = 1;
  std::string scene;
  std::string out;
  int steps = 20;
  int held_out = 5;
  uint64_t seed = 1;
  int threads = 2;
  int components = 20;
  int waypoints = 64;
  int iterations = 50;
  double tick = 0.25;
  double duration = 3.0;
  double frame_period = 1.0 / 30.0;
  // interference
  int runs = 10;
  int substeps = 10;
  std::string goal;
  // switch
  double approach = 0.3;
  double start_margin = 0.5;
  double max_cup_distance = 0.2;
  std::vector<std::string> cup_classes;
};

// Where the real recordings are looked for: $FORESIGHT_DATA_DIR, else beside the source tree.
std::string DataDir() {
  if (const char* env = std::getenv("FORESIGHT_DATA_DIR"); env != nullptr && *env != '\0') {
    return env;
  }
  return FORESIGHT_DEFAULT_DATA_DIR;
}

motion::MotionLibrary ChooseLibrary(const ExperimentOptions& o) {
  std::string dir = o.library;
  if (dir.empty() && !o.synthetic) {
    const std::string real = DataDir() + "/iros8";
    if (std::filesystem::is_directory(real)) dir = real;
  }
  if (dir.empty()) {
    motion::SynthParams sp;
    sp.seed = o.synth_seed;
    std::cout << "library: synthetic (foresight synth, seed " << o.synth_seed << "; "
              << (o.synthetic ? std::string("--synthetic")
                              : "the real recordings were not found in " + DataDir())
              << ")\n";
    return motion::SynthesizeLibrary(sp);
  }
  motion::MotionLibrary library = motion::LoadLibrary(dir);
  PrintLibraryNotes(library, std::cerr);
  std::cout << "library: " << dir << (library.synthetic ? " (synthetic)" : "") << ", "
            << library.classes.size() << " classes, " << library.total_trajectories()
            << " motions\n";
  return library;
}

std::shared_ptr<const session::PlanningWorld> World(const ExperimentOptions& o,
                                                    const std::string& default_scene) {
  const std::string path =
      o.scene.empty() ? std::string(FORESIGHT_SCENES_DIR) + "/" + default_scene : o.scene;
  std::cout << "scene: " << path << "\n";
  return session::BuildPlanningWorld(planning::LoadScene(path, RobotLoading(o.robot_path)));
}

experiment::CommonParams Common(const ExperimentOptions& o) {
  experiment::CommonParams p;
  p.training.gmm.components = o.components;
  p.training.gmm.seed = o.seed;
  p.training.threads = o.threads;
  p.planner.stomp.waypoints = o.waypoints;
  p.planner.stomp.iterations = o.iterations;
  p.planner.stomp.duration = o.duration;
  p.planner.tick_duration = o.tick;
  p.steps = o.steps;
  p.held_out = o.held_out;
  p.seed = o.seed;
  p.frame_period = o.frame_period;
  p.threads = o.threads;
  p.calibrate = !o.uncalibrated;
  if (o.relative) p.training.classifier.relative_dofs = model::DefaultRelativeDofs();
  return p;
}

// Writes DIR/name with `write`.
void WriteFile(const std::string& dir, const std::string& name,
               const std::function<void(std::ostream&)>& write) {
  WriteOutputFile((std::filesystem::path(dir) / name).string(), write);
}

experiment::ExperimentProgress Bar(ProgressBar* bar) {
  return [bar](int done, int total, const std::string& what) { bar->Update(done, total, what); };
}

int RunInterferenceCmd(const ExperimentOptions& o) {
  MakeOutputDirectory(o.out);
  const motion::MotionLibrary library = ChooseLibrary(o);
  const std::shared_ptr<const session::PlanningWorld> world = World(o, "pr2_two_cups.json");
  experiment::InterferenceParams p;
  p.common = Common(o);
  p.runs = o.runs;
  p.substeps = o.substeps;
  p.goal = o.goal;
  ProgressBar bar("interference");
  const experiment::InterferenceResult r =
      experiment::RunInterference(library, world, p, Bar(&bar));
  bar.Finish();
  const std::string title = "Interference (Table I): " + r.scene + ", task " + r.goal;
  WriteFile(o.out, "interference.csv", [&](std::ostream& s) { WriteInterferenceCsv(r, s); });
  WriteFile(o.out, "interference_runs.csv",
            [&](std::ostream& s) { WriteInterferenceRunsCsv(r, s); });
  WriteFile(o.out, "interference.md",
            [&](std::ostream& s) { WriteInterferenceMarkdown(r, title, s); });
  WriteFile(o.out, "interference.svg", [&](std::ostream& s) { WriteInterferenceSvg(r, title, s); });
  WriteInterferenceMarkdown(r, title, std::cout);
  std::cout << std::fixed << std::setprecision(1) << r.seconds << " s; wrote interference.csv, "
            << "interference_runs.csv, interference.md and interference.svg in " << o.out << "\n";
  return kExitOk;
}

int RunSwitchCmd(const ExperimentOptions& o) {
  MakeOutputDirectory(o.out);
  const motion::MotionLibrary library = ChooseLibrary(o);
  const std::shared_ptr<const session::PlanningWorld> world = World(o, "pr2_two_cups_facing.json");
  experiment::SwitchParams p;
  p.common = Common(o);
  p.approach = o.approach;
  p.start_margin = o.start_margin;
  p.max_cup_distance = o.max_cup_distance;
  p.cup_classes = o.cup_classes;
  ProgressBar bar("switch");
  const experiment::SwitchResult r = experiment::RunSwitch(library, world, p, Bar(&bar));
  bar.Finish();
  const std::string title = "Task switch (Fig. 9): " + r.scene;
  WriteFile(o.out, "switch.csv", [&](std::ostream& s) { WriteSwitchCsv(r, s); });
  WriteFile(o.out, "switch_steps.csv", [&](std::ostream& s) { WriteSwitchStepsCsv(r, s); });
  WriteFile(o.out, "switch.md", [&](std::ostream& s) { WriteSwitchMarkdown(r, title, s); });
  WriteFile(o.out, "switch.svg", [&](std::ostream& s) { WriteSwitchSvg(r, title, s); });
  WriteSwitchMarkdown(r, title, std::cout);
  std::cout << std::fixed << std::setprecision(1) << r.seconds << " s; wrote switch.csv, "
            << "switch_steps.csv, switch.md and switch.svg in " << o.out << "\n";
  return kExitOk;
}

void CommonOptions(CLI::App* cmd, ExperimentOptions* o) {
  AddRobotPathOption(cmd, &o->robot_path);
  cmd->add_option("--out", o->out,
                  "Directory to write the CSV, markdown table and SVG plot into (created)")
      ->required();
  cmd->add_option("--library", o->library,
                  "Motion library directory (compound or raw layout). Default: the real iros8 "
                  "recordings in $FORESIGHT_DATA_DIR (else ../shared/data/mainprice2013 beside "
                  "the source tree) when present, else a synthetic library")
      ->check(CLI::ExistingDirectory);
  cmd->add_flag("--synthetic", o->synthetic,
                "Use a synthetic library (`foresight synth` defaults) even when the real "
                "recordings are present")
      ->excludes("--library");
  cmd->add_option("--synth-seed", o->synth_seed, "Seed of the synthetic library")
      ->capture_default_str();
  cmd->add_option("--scene", o->scene, "Scene file (default: see the command's description)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--steps", o->steps, "Replanning steps (ticks) per run")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  cmd->add_option("--held-out", o->held_out,
                  "Held-out motions, left out of training (switch: per cup class)")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  cmd->add_option("--seed", o->seed, "Base seed of the planner noise and of EM")
      ->capture_default_str();
  cmd->add_option("--threads", o->threads, "Sessions (and training classes) run concurrently")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  cmd->add_option("--components", o->components, "Gaussians per class of the motion model")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  cmd->add_option("--waypoints", o->waypoints, "STOMP waypoints per plan")
      ->capture_default_str()
      ->check(CLI::Range(7, 10000));
  cmd->add_option("--iterations", o->iterations, "STOMP iterations per task and tick")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000));
  cmd->add_option("--tick", o->tick, "Robot motion executed per replanning step, s")
      ->capture_default_str()
      ->check(CLI::Range(1e-3, 60.0));
  cmd->add_option("--duration", o->duration, "Nominal start-to-goal time of a plan, s")
      ->capture_default_str()
      ->check(CLI::Range(1e-3, 600.0));
  cmd->add_option("--frame-period", o->frame_period,
                  "Time between samples when the library is index-timed (compound files), s")
      ->capture_default_str()
      ->check(CLI::Range(1e-4, 10.0));
  cmd->add_flag("--uncalibrated", o->uncalibrated,
                "Use the plain (uncalibrated) classifier posterior instead of calibrating it on "
                "the training motions as `foresight train` does");
  cmd->add_flag("--relative", o->relative,
                "Classify with the pelvis translation relative to the motion's first posture, as "
                "`foresight train` does by default, instead of absolute postures as the paper "
                "does: where the person stands then no longer counts as evidence of the motion");
}

}  // namespace

CommandRunner RegisterExperiment(CLI::App& app) {
  auto o = std::make_shared<ExperimentOptions>();
  CLI::App* cmd = app.add_subcommand(
      "experiment",
      "The paper's experiments (Mainprice & Berenson, IROS 2013) on the online planning loop: "
      "each held-out human motion is streamed in time into a planning session (classifier -> "
      "predicted occupancy -> STOMP replanner) while the simulated PR2 replans every tick. The "
      "motion model is trained on the library without the held-out motions. Exit codes: 0 ok, "
      "1 bad data or a failed run, 2 bad command line.");
  cmd->require_subcommand(1);
  CLI::App* interference = cmd->add_subcommand(
      "interference",
      "Table I: the robot's one task is the candidate goal (the scene's goals, and one 0.1 m "
      "above the padded hand of each class's mean reach) whose naive path conflicts the most "
      "with the human motions (scene default scenes/pr2_two_cups.json); the most conflicting "
      "motions, from as many classes as possible, whose volume leaves the robot's start and goal "
      "free are held out. Each is replayed --runs times "
      "(different planner seeds) in naive and predicted mode; the cost is the interference "
      "integral of the executed robot motion on the final prediction (the posterior after the "
      "whole motion). Writes interference.csv (trajectory,class,conflict,naive_cost,...,"
      "predicted_cost,...,ratio,reached_goal,final_class), interference_runs.csv, "
      "interference.md and interference.svg.");
  CommonOptions(interference, o.get());
  interference->add_option("--runs", o->runs, "Planner seeds per held-out motion and mode")
      ->capture_default_str()
      ->check(CLI::Range(1, 10000));
  interference
      ->add_option("--substeps", o->substeps,
                   "Samples of the executed motion per tick in the cost integral")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  interference->add_option("--goal", o->goal,
                           "Candidate goal the robot reaches for: a scene goal or above_<class> "
                           "(default: the most conflicting)");
  CLI::App* sw = cmd->add_subcommand(
      "switch",
      "Fig. 9: two cups, the robot facing the person (scene default "
      "scenes/pr2_two_cups_facing.json). The class reaching each cup is the one whose mean final "
      "hand position is nearest to it; --held-out motions of each are left out. The robot starts "
      "on its way to the cup the person reaches for and replans both tasks with the current "
      "occupancy and with the predicted occupancy; the switch step is the first step from which "
      "it keeps going for the other cup. Writes switch.csv (trajectory,cup,class,mode,"
      "switch_step,first_task; -1 = never), switch_steps.csv (per step: every task's cost, "
      "the winner, every task's interference term and the class posterior planned with), "
      "switch.md and switch.svg.");
  CommonOptions(sw, o.get());
  sw->add_option("--approach", o->approach,
                 "Share of the way to the person's cup the robot has already gone at the start")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.99));
  sw->add_option("--start-margin", o->start_margin,
                 "The robot starts (at least --approach of the way along) where the person's cup "
                 "is nearer than the other cup by this joint-space distance, rad")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  sw->add_option("--max-cup-distance", o->max_cup_distance,
                 "Largest horizontal distance of a class's mean final hand position to its cup, m")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  sw->add_option("--cup-class", o->cup_classes,
                 "Class (name or 0-based index) reaching each scene goal, in goal order, instead "
                 "of the nearest (repeat once per goal)");
  return [o, interference] {
    return interference->parsed() ? RunInterferenceCmd(*o) : RunSwitchCmd(*o);
  };
}

}  // namespace foresight::client
