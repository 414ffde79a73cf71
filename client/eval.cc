// `foresight eval loo` and `foresight eval holdout`.
#include <cmath>
#include <iomanip>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "client/command.h"
#include "client/output.h"
#include "client/progress.h"
#include "client/summary.h"
#include "core/common/stats.h"
#include "core/eval/evaluation.h"
#include "core/model/bundle.h"
#include "core/model/training.h"
#include "core/motion/joint_set.h"
#include "core/motion/library.h"
#include "core/prediction/classifier.h"

namespace foresight::client {
namespace {

struct EvalOptions {
  std::string library;
  std::string model;
  std::string out;
  std::string plot;
  std::string outcomes;
  std::string calibrate;
  double time_warp = 1.0;
  int components = 20;
  uint64_t seed = 1;
  int seeds = 1;
  int em_restarts = 1;
  // The classifier evaluated (its defaults are the served model's).
  model::ClassifierConfig classifier;
  std::string scorer = "speed";
  int threads = 2;
  bool peer = true;
  bool absolute = false;
  std::string calibration_key = "progress";
  std::string calibration_loss = "brier";
  // What the classifier is fed: "angles" (the recorded postures) or "keypoints".
  std::string input = "angles";
  eval::KeypointInputParams keypoints;
  bool given_body_scale = false;
  bool train_on_keypoints = false;
};

// The keypoint input of the options (unset for angle input).
std::optional<eval::KeypointInputParams> KeypointInput(const EvalOptions& o) {
  if (o.input != "keypoints") return std::nullopt;
  eval::KeypointInputParams k = o.keypoints;
  k.estimate_body_scale = !o.given_body_scale;
  eval::ValidateKeypointInputParams(k);
  return k;
}

// What the fit through keypoints made of the test trajectories.
void PrintKeypointFit(const eval::KeypointFitSummary& s, std::ostream& out) {
  const eval::KeypointInputParams& k = s.params;
  out << std::setprecision(3) << "keypoint input: " << k.joint_set << ", noise sd " << k.noise_sd
      << " m, dropout " << k.dropout << ", body scale " << k.body_scale
      << (k.estimate_body_scale ? " (estimated by the fit)" : " (given to the fit)") << ", seed "
      << k.seed << "\n";
  out << "  fits accepted " << s.accepted << " of " << s.frames << " frames, " << s.cold_starts
      << " cold starts; residual mean " << std::setprecision(4) << s.residual_mean << " m\n";
  out << "  joint-angle error (RMS over the angle DoFs) " << s.angle_rms << " rad; per DoF:";
  for (int d = 0; d < motion::kHumanDof; ++d) {
    if (motion::IsAngleDof(d))
      out << " " << motion::HumanDofNames()[d] << " " << s.angle_rms_per_dof(d);
  }
  out << "\n  hand position error: RMS " << s.hand_rms << " m, median " << s.hand_p50
      << ", 95th percentile " << s.hand_p95 << ", max " << s.hand_max << "\n";
  out << "  estimated body scale over the trajectories: " << s.body_scale_min << " - "
      << s.body_scale_max << "\n";
}

motion::MotionLibrary Load(const std::string& dir) {
  motion::MotionLibrary library = motion::LoadLibrary(dir);
  PrintLibraryNotes(library, std::cerr);
  return library;
}

// What the worst ECE of the curve would be if the posteriors were perfectly calibrated.
void PrintWorstEceTest(const eval::WorstEceTest& t, int trajectories, std::ostream& out) {
  const auto quantile = [&](double q) { return common::Percentile(t.null, q); };
  out << std::setprecision(3) << "calibration test: worst ECE " << t.worst_ece << " at "
      << std::setprecision(0) << 100 * t.fraction << "% observed; perfectly calibrated posteriors "
      << "like these on " << trajectories << " trajectories would show a worst ECE of "
      << std::setprecision(3) << quantile(0.5) << " (median; 5-95%: " << quantile(0.05) << "-"
      << quantile(0.95) << ", lowest of " << t.null.size() << " draws " << t.null.front()
      << "), at least " << t.worst_ece << " in " << std::setprecision(1) << 100 * t.p
      << "% of draws (ece_p: the same test per fraction)\n";
}

// runs: the evaluations r combines (one per seed), whose outcomes --outcomes writes.
void Report(const eval::EvalResult& r, const std::vector<eval::EvalResult>& runs,
            const EvalOptions& o, const std::string& title) {
  WriteOutputFile(o.out, [&](std::ostream& s) { eval::WriteCsv(r, s); });
  if (!o.outcomes.empty()) {
    WriteOutputFile(o.outcomes, [&](std::ostream& s) { eval::WriteOutcomesCsv(runs, s); });
  }
  if (!o.plot.empty()) {
    std::vector<eval::ReferenceCurve> refs;
    if (o.peer) {
      refs.push_back({"paper (IROS'13)", {0.43, 0.60, 0.80}, {0.50, 0.80, 0.92}});
      refs.push_back({"sklearn peer, rafi8", {0.40, 0.60, 0.80}, {0.46, 0.87, 0.915}});
    }
    WriteOutputFile(o.plot, [&](std::ostream& s) { eval::WriteSvg(r, title, refs, s); });
  }
  std::cout << title << ": " << r.trajectories << " trajectories, " << r.classes << " classes, "
            << std::fixed << std::setprecision(2) << r.seconds << " s\n";
  const bool spread = !r.rows.empty() && r.rows.front().seeds > 1;
  if (spread) {
    std::cout << "mean over " << r.rows.front().seeds << " EM seeds; recognition spread as sd "
              << "[lowest, highest]\n";
  }
  std::cout << "fraction  recognition  ece     ece_p   brier   nll" << (spread ? "     spread" : "")
            << "\n";
  for (const eval::FractionMetrics& m : r.rows) {
    std::cout << std::setprecision(2) << "  " << m.fraction << "     " << std::setprecision(1)
              << std::setw(5) << 100 * m.recognition << "%    " << std::setprecision(3) << m.ece
              << "   " << m.ece_p << "   " << m.brier << "   " << m.nll;
    if (spread) {
      std::cout << std::setprecision(1) << "   " << 100 * m.recognition_sd << " ["
                << 100 * m.recognition_min << ", " << 100 * m.recognition_max << "]";
    }
    std::cout << "\n";
  }
  PrintWorstEceTest(eval::TestWorstEce(r), r.trajectories, std::cout);
  PrintCalibration(r.calibration, std::cout);
  if (r.keypoint_fit) PrintKeypointFit(*r.keypoint_fit, std::cout);
  std::cout << "wrote " << o.out << (o.plot.empty() ? "" : ", " + o.plot)
            << (o.outcomes.empty() ? "" : ", " + o.outcomes) << "\n";
}

// Readies every file the evaluation writes, so that no evaluation is lost to a bad path.
void PrepareOutputs(const EvalOptions& o) {
  for (const std::string* file : {&o.out, &o.plot, &o.outcomes}) {
    if (!file->empty()) PrepareOutputFile(*file);
  }
}

int RunLoo(const EvalOptions& o) {
  eval::EvalParams p;
  p.keypoints = KeypointInput(o);
  if (o.train_on_keypoints && !p.keypoints) {
    throw std::invalid_argument("--train-on-keypoints needs --input keypoints");
  }
  PrepareOutputs(o);
  motion::MotionLibrary library = Load(o.library);
  std::optional<eval::KeypointFitSummary> library_fit;
  if (o.train_on_keypoints) {
    // The whole library through keypoints: the class models learn the fit's postures, and the
    // test trajectories are those same fits.
    std::vector<eval::KeypointTrajectory> fits;
    library =
        eval::FitLibraryThroughKeypoints(library, *p.keypoints, o.classifier.frame_period, &fits);
    library_fit = eval::SummariseKeypointFits(fits, *p.keypoints);
    p.keypoints.reset();
  }
  p.gmm.components = o.components;
  p.gmm.seed = o.seed;
  p.gmm.restarts = o.em_restarts;
  p.classifier = o.classifier;
  p.classifier.scorer = o.scorer == "chain"  ? prediction::ScorerKind::kPhaseChain
                        : o.scorer == "both" ? prediction::ScorerKind::kBoth
                                             : prediction::ScorerKind::kSpeedMixture;
  if (o.absolute) p.classifier.relative_dofs.clear();
  p.classifier.calibration_loss = o.calibration_loss == "log" ? prediction::CalibrationLoss::kLog
                                                              : prediction::CalibrationLoss::kBrier;
  p.classifier.calibration_key = o.calibration_key == "postures"
                                     ? prediction::CalibrationKey::kDistinctPostures
                                     : prediction::CalibrationKey::kProgress;
  p.time_warp = o.time_warp;
  p.threads = o.threads;
  if (o.seeds > 1 && !o.calibrate.empty()) {
    throw std::invalid_argument(
        "--calibrate stores one evaluation's calibration; run it with --seeds 1 (got --seeds " +
        std::to_string(o.seeds) + ")");
  }
  if (o.classifier.hand_weight > 0.0 && !o.calibrate.empty()) {
    // Refuse before any work: the stored calibration would be for an expert the bundle lacks.
    const std::shared_ptr<const model::MotionModel> m = model::ReadBundleFile(o.calibrate);
    for (const model::ClassModel& c : m->classes()) {
      if (!c.hand_gmm) {
        throw std::invalid_argument(
            o.calibrate + " has no hand GMM in class '" + c.name +
            "' (trained with --hand-weight 0 or before the hand expert): run --calibrate with "
            "--hand-weight 0, or retrain it");
      }
    }
  }
  std::vector<eval::EvalResult> runs;
  for (int k = 0; k < o.seeds; ++k) {
    p.gmm.seed = o.seed + static_cast<uint64_t>(k);
    ProgressBar bar(o.seeds > 1 ? "leave-one-out, seed " + std::to_string(p.gmm.seed) + " (" +
                                      std::to_string(k + 1) + "/" + std::to_string(o.seeds) + ")"
                                : std::string("leave-one-out"));
    runs.push_back(eval::RunLeaveOneOut(
        library, p, [&](int done, int total) { bar.Update(done, total, "trajectories"); }));
    bar.Finish();
  }
  eval::EvalResult r = eval::CombineSeeds(runs);
  if (library_fit) r.keypoint_fit = library_fit;
  std::ostringstream title;
  title << "leave-one-out, " << o.library << ", time warp " << o.time_warp;
  if (p.keypoints) title << ", keypoint input";
  if (library_fit) title << ", trained and tested on keypoints";
  if (o.seeds > 1) {
    title << ", seeds " << o.seed << ".." << o.seed + static_cast<uint64_t>(o.seeds - 1);
  }
  Report(r, runs, o, title.str());
  if (!o.calibrate.empty()) {
    const std::shared_ptr<const model::MotionModel> m = model::ReadBundleFile(o.calibrate);
    model::ModelInfo info = m->info();
    // The bundle's classifier GMMs fix the features and how they were fitted: keep its relative
    // DoF, phase scale, floor and hand components; take the scoring and calibration evaluated.
    const model::ClassifierConfig stored = info.classifier;
    if (stored.relative_dofs != r.classifier.relative_dofs) {
      std::cerr << "warning: " << o.calibrate
                << " scores other relative DoF than this evaluation; the calibration may not fit\n";
    }
    info.classifier = r.classifier;
    info.classifier.relative_dofs = stored.relative_dofs;
    info.classifier.time_scale = stored.time_scale;
    info.classifier.covariance_floor = stored.covariance_floor;
    info.classifier.hand_components = stored.hand_components;
    info.calibration = r.calibration;
    const model::MotionModel updated(info, m->human_model().params(), m->grid(), m->classes());
    model::WriteBundleFile(updated, o.calibrate);
    std::cout << "stored the classifier settings and calibration in " << o.calibrate << "\n";
  }
  return kExitOk;
}

int RunHoldoutCmd(const EvalOptions& o) {
  PrepareOutputs(o);
  const std::shared_ptr<const model::MotionModel> m = model::ReadBundleFile(o.model);
  if (!m->info().calibration.calibrated) {
    std::cerr << "note: " << o.model
              << " holds no calibration (train it without --no-calibrate, or run "
                 "`foresight eval loo --calibrate`); the posterior is "
                 "the uncalibrated softmax\n";
  }
  eval::EvalParams p;
  p.keypoints = KeypointInput(o);
  const motion::MotionLibrary library = Load(o.library);
  p.time_warp = o.time_warp;
  p.threads = o.threads;
  ProgressBar bar("holdout");
  const eval::EvalResult r = eval::RunHoldout(
      *m, library, p, [&](int done, int total) { bar.Update(done, total, "trajectories"); });
  bar.Finish();
  Report(r, {r}, o,
         "holdout, " + o.model + " on " + o.library + (p.keypoints ? ", keypoint input" : ""));
  return kExitOk;
}

void CommonOptions(CLI::App* cmd, EvalOptions* o) {
  cmd->add_option("--library", o->library, "Motion library directory (compound or raw layout)")
      ->required()
      ->check(CLI::ExistingDirectory);
  cmd->add_option(
         "--out", o->out,
         "CSV to write: fraction,recognition,ece,brier,nll,mean_confidence,trajectories,"
         "ece_floor,recognition_sd,recognition_min,recognition_max,seeds,ece_p (one row per "
         "observed fraction 0.05..1.00; ece_floor: the mean ECE of labels drawn from "
         "the posteriors themselves, i.e. of a perfectly calibrated predictor on as many "
         "trajectories; ece_p: the share of those draws with an ECE at least ece)")
      ->required();
  cmd->add_option("--plot", o->plot, "Also draw recognition and ECE vs fraction to this SVG");
  cmd->add_option("--outcomes", o->outcomes,
                  "Also write what every test trajectory showed at every fraction to this CSV: "
                  "seed,class,trajectory,index,fraction,predicted,correct,confidence,p_true and "
                  "the posterior of each class (p_<class>): which motions the errors come from, "
                  "mistaken for which class, how confidently; then fold (the calibration's "
                  "cross-fit fold, -1 in a holdout), postures, progress (the calibration "
                  "coordinates) and each class's raw score (score_<class>, summed "
                  "log-likelihood): what a calibration is fitted on");
  cmd->add_option("--time-warp", o->time_warp,
                  "Play every test trajectory F times slower (F < 1: faster), resampled at the "
                  "same frame rate, against models trained at normal speed")
      ->capture_default_str()
      ->check(CLI::Range(0.1, 10.0));
  cmd->add_option("--threads", o->threads, "Worker threads")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  cmd->add_flag("!--no-reference", o->peer,
                "Do not draw the paper's and the peer's points on the plot");
  cmd->add_option("--input", o->input,
                  "What the classifier is fed: angles (the recorded postures) or keypoints (each "
                  "test trajectory, after --time-warp, turned into a body tracker's keypoints by "
                  "the human model's forward kinematics, perturbed as the --keypoint-* options "
                  "say, and fitted back by inverse kinematics frame by frame, as the server fits "
                  "them; the calibration is still fitted on the recorded postures). Also prints "
                  "the fit's joint-angle and hand position errors")
      ->capture_default_str()
      ->check(CLI::IsMember({"angles", "keypoints"}));
  cmd->add_option("--joint-set", o->keypoints.joint_set,
                  "With --input keypoints: the tracker's joint set (azure_kinect: Azure Kinect "
                  "Body Tracking's 32 joints; body_25: OpenPose BODY_25)")
      ->capture_default_str()
      ->check(CLI::IsMember(motion::BuiltinJointSetNames()));
  cmd->add_option("--keypoint-noise", o->keypoints.noise_sd,
                  "With --input keypoints: sd of the Gaussian noise on every keypoint "
                  "coordinate, m")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--dropout", o->keypoints.dropout,
                  "With --input keypoints: probability that a keypoint is missing from a frame")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.99));
  cmd->add_option("--body-scale", o->keypoints.body_scale,
                  "With --input keypoints: every length of the person's body times this (a "
                  "person of another size); the fit estimates it from the first second")
      ->capture_default_str()
      ->check(CLI::Range(0.7, 1.4));
  cmd->add_flag("--given-body-scale", o->given_body_scale,
                "With --input keypoints: give the fit --body-scale instead of estimating it");
  cmd->add_option("--fit-noise", o->keypoints.fit.keypoint_sd,
                  "With --input keypoints: the keypoint noise (sd, m) the fit's motion model "
                  "assumes: larger smooths more and follows later")
      ->capture_default_str()
      ->check(CLI::Range(0.001, 1.0));
  cmd->add_flag("!--no-smoothing", o->keypoints.fit.smooth,
                "With --input keypoints: fit every frame alone, without the motion model");
  cmd->add_option("--keypoint-seed", o->keypoints.seed,
                  "With --input keypoints: seed of the noise and dropout draws")
      ->capture_default_str();
}

}  // namespace

CommandRunner RegisterEval(CLI::App& app) {
  auto o = std::make_shared<EvalOptions>();
  CLI::App* cmd = app.add_subcommand(
      "eval",
      "Measure early recognition: recognition rate, expected calibration error (10 bins) and "
      "Brier score of the online classifier's posterior vs the observed fraction of each motion.");
  cmd->require_subcommand(1);
  CLI::App* loo = cmd->add_subcommand(
      "loo",
      "Leave-one-out on a library (the paper's Fig. 6): each trajectory is held out in turn, its "
      "class refitted without it, and the trajectory streamed posture by posture through the "
      "online classifier, which never learns its length. Also fits the posterior calibration.");
  CommonOptions(loo, o.get());
  loo->add_option("--components", o->components, "Gaussians per class")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  loo->add_option("--seed", o->seed, "Seed of the k-means++ initialisation")->capture_default_str();
  loo->add_option("--em-restarts", o->em_restarts,
                  "EM fits per class from successive k-means++ seedings; the one of the highest "
                  "log-likelihood is kept")
      ->capture_default_str()
      ->check(CLI::Range(1, 100));
  loo->add_option("--seeds", o->seeds,
                  "Repeat the evaluation with this many EM seeds (--seed, --seed + 1, ...) and "
                  "report the mean, with the recognition's sd, lowest and highest per fraction "
                  "(the curve moves by 1-3 points with the seed)")
      ->capture_default_str()
      ->check(CLI::Range(1, 100));
  loo->add_option("--states", o->classifier.chain.states, "Phase states per class chain")
      ->capture_default_str()
      ->check(CLI::Range(2, 1000));
  loo->add_option("--time-scale", o->classifier.time_scale,
                  "Multiplier of the sample index in the classifier GMMs' phase feature (0 = "
                  "automatic; the default is what `foresight train` uses)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  loo->add_option("--chain-floor", o->classifier.chain.covariance_floor,
                  "Added to the diagonal of every phase state's covariance, rad^2 / m^2")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  loo->add_option("--scorer", o->scorer,
                  "Per-class experts: speed (joint [t, q] GMM averaged over speed hypotheses), "
                  "chain (phase chain) or both (sum of the two)")
      ->capture_default_str()
      ->check(CLI::IsMember({"speed", "chain", "both"}));
  loo->add_option("--gmm-floor", o->classifier.covariance_floor,
                  "Added to every GMM covariance's diagonal in every EM step, squared data units")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  loo->add_option("--speeds", o->classifier.speed.hypotheses,
                  "Speed hypotheses of the speed mixture (log-spaced, --speed-min..--speed-max)")
      ->capture_default_str()
      ->check(CLI::Range(1, 101));
  loo->add_option("--speed-min", o->classifier.speed.min_speed,
                  "Slowest speed hypothesis (x nominal)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  loo->add_option("--speed-max", o->classifier.speed.max_speed,
                  "Fastest speed hypothesis (x nominal)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  loo->add_option("--speed-prior", o->classifier.speed.prior_log_sd,
                  "Std dev of log(speed) of the log-normal speed prior (0 = uniform)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  loo->add_option(
         "--speed-floor", o->classifier.speed.covariance_floor,
         "Added to the diagonal of the speed mixture's conditional covariances, rad^2 / m^2")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  loo->add_option("--relative-dofs", o->classifier.relative_dofs,
                  "DoF indices the classifier takes relative to the motion's first posture "
                  "(default: the pelvis translation, 0 1 2)")
      ->check(CLI::Range(0, 11));
  loo->add_flag("--absolute", o->absolute, "Classify absolute postures (no relative DoF)");
  loo->add_option("--outlier-weight", o->classifier.outlier_weight,
                  "Weight of the library-wide outlier Gaussian in every class's per-posture "
                  "likelihood (bounds what one unusual posture costs a class), 0 = off")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.999));
  loo->add_option("--outlier-per-class", o->classifier.outlier_per_class,
                  "true: one outlier Gaussian per class (its own spread); false: one pooled over "
                  "every class")
      ->capture_default_str();
  loo->add_option("--outlier-per-hypothesis", o->classifier.outlier_per_hypothesis,
                  "true: apply the outlier model to every speed hypothesis's density; false: to "
                  "each class's speed-averaged density")
      ->capture_default_str();
  loo->add_option("--hand-weight", o->classifier.hand_weight,
                  "Weight of a second expert per class scoring the hand's displacement since the "
                  "motion's first posture (a speed mixture over [phase, hand], fitted like the "
                  "posture GMM), added to each class's score; 0 = off")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 100.0));
  loo->add_option("--hand-components", o->classifier.hand_components,
                  "Gaussians per class of the hand expert")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  loo->add_option("--calibration-knots", o->classifier.calibration_knots,
                  "Knots of the piecewise posterior calibration (over --calibration-key)")
      ->capture_default_str()
      ->check(CLI::Range(1, 50));
  loo->add_option(
         "--calibration-key", o->calibration_key,
         "What the calibration knots are placed on: progress (distance reached, robust to a "
         "slower motion) or postures (distinct postures seen)")
      ->capture_default_str()
      ->check(CLI::IsMember({"progress", "postures"}));
  loo->add_option("--calibration-loss", o->calibration_loss,
                  "What the calibration fit minimises: brier (the Brier score, bounded: a few "
                  "prefixes that confidently look like another class weigh like any error) or log "
                  "(the negative log-likelihood, which those few dominate)")
      ->capture_default_str()
      ->check(CLI::IsMember({"brier", "log"}));
  loo->add_option("--calibrate", o->calibrate,
                  "Store the fitted calibration and chain settings in this model bundle (rewritten "
                  "in place; train it on the same library)")
      ->check(CLI::ExistingFile);
  loo->add_flag("--train-on-keypoints", o->train_on_keypoints,
                "With --input keypoints: pass every trajectory of the library through the "
                "keypoints and the fit, the training ones too, as a team that records its "
                "classes with its tracker trains on them (`foresight train` on a keypoint "
                "library)");
  CLI::App* holdout = cmd->add_subcommand(
      "holdout",
      "Evaluate a trained model bundle (and its stored calibration) on another library "
      "with the same classes in the same order.");
  holdout->add_option("--model", o->model, "Model bundle from `foresight train`")
      ->required()
      ->check(CLI::ExistingFile);
  CommonOptions(holdout, o.get());
  return [o, loo] { return loo->parsed() ? RunLoo(*o) : RunHoldoutCmd(*o); };
}

}  // namespace foresight::client
