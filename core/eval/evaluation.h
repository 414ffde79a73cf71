#pragma once

#include <Eigen/Core>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "core/eval/keypoint_input.h"
#include "core/model/classifier_config.h"
#include "core/model/motion_model.h"
#include "core/model/recognizer.h"
#include "core/motion/library.h"
#include "core/prediction/calibration.h"
#include "core/prediction/classifier.h"
#include "core/prediction/gmm.h"

namespace foresight::eval {

// The observed fractions the tables report: 0.05, 0.10, ..., 1.00.
using model::DefaultFractions;

// Metrics of the posteriors at one observed fraction over all test trajectories.
struct FractionMetrics {
  double fraction = 0.0;     // observed fraction of each test trajectory (evaluator-only knowledge)
  double recognition = 0.0;  // strict argmax accuracy in [0, 1] (ties count as errors)
  double ece = 0.0;    // expected calibration error, 10 equal-width bins of the top probability
  double brier = 0.0;  // multi-class Brier score, sum_c (p_c - 1[c = true])^2, averaged
  double nll = 0.0;    // mean -log p(true class), nats
  double mean_confidence = 0.0;  // mean top-class probability
  int trajectories = 0;
  // Expected ECE of these same posteriors if they were perfectly calibrated (labels drawn from
  // them; seeded Monte Carlo): the part of `ece` that is sampling noise of the finite test set.
  double ece_floor = 0.0;
  // The ECE of each of those draws (ece_floor is their mean). Draw d gives trajectory i the same
  // uniform at every fraction and in every seed's evaluation, so the draws line up across rows and
  // runs (a trajectory drawn "wrong" early tends to stay so, as a real one does).
  std::vector<double> ece_null;
  // A calibration test at this fraction: the share of those draws whose ECE is at least `ece`.
  // Near 0: more miscalibration than this many trajectories explain; NaN without draws.
  double ece_p = std::numeric_limits<double>::quiet_NaN();
  // Evaluations this row averages (CombineSeeds); 1 for a single run, whose spread is 0 and
  // whose min and max equal `recognition`.
  int seeds = 1;
  // Sample standard deviation, minimum and maximum of `recognition` over those evaluations.
  double recognition_sd = 0.0;
  double recognition_min = 0.0;
  double recognition_max = 0.0;
};

// Recognition, ECE, Brier and NLL of posteriors (rows = samples, cols = classes; rows sum to 1)
// against labels. Throws std::invalid_argument for mismatched sizes, no rows, or a label outside
// the columns.
[[nodiscard]] FractionMetrics ComputeMetrics(const Eigen::Ref<const Eigen::MatrixXd>& posteriors,
                                             const std::vector<int>& labels);

// The test trajectory played `factor` times slower (factor < 1: faster): resampled by linear
// interpolation to round(size * factor) postures at the same nominal frame rate, so that it lasts
// `factor` times longer. factor 1 returns the input. Throws std::invalid_argument for factor <= 0
// or a result with fewer than 2 postures.
[[nodiscard]] motion::Trajectory TimeWarp(const motion::Trajectory& in, double factor);

// Settings of a leave-one-out or holdout evaluation.
struct EvalParams {
  // EM settings of the class GMMs (components, seed, restarts, tolerance); the covariance floor
  // is classifier.covariance_floor's.
  prediction::GmmFitParams gmm;
  // Postures per training trajectory after resampling, >= 2; the GMMs' phase feature is the
  // sample index times classifier.time_scale.
  int samples_per_trajectory = 100;
  // The classifier evaluated: features, experts, hand expert and calibration settings; its
  // "0 = measured" fields are measured on the library (model::MeasureClassifier). Its calibrate
  // flag is not used: leave-one-out always fits a calibration.
  model::ClassifierConfig classifier;
  // Play every test trajectory this many times slower (< 1: faster); 1 = as recorded.
  double time_warp = 1.0;
  // Folds of the calibration cross-fit: the posterior of a test trajectory is calibrated with
  // parameters fitted on the unwarped leave-one-out scores of the other folds only, >= 2.
  int calibration_folds = 5;
  // Worker threads for the folds, >= 1.
  int threads = 2;
  // Observed fractions to report, each in (0, 1].
  std::vector<double> fractions = DefaultFractions();
  // Set: every test trajectory (after the time warp) reaches the classifier as a body tracker's
  // keypoints fitted back by inverse kinematics (FitThroughKeypoints); the calibration is still
  // fitted on the recorded postures, as `foresight train` fits it. Unset: the recorded postures.
  std::optional<KeypointInputParams> keypoints;
};

// What one test trajectory's stream showed at every reported fraction.
struct TrajectoryOutcome {
  int label = 0;       // true class
  int index = 0;       // trajectory index within its class
  std::string source;  // motion::Trajectory::source (may be empty)
  // Per fraction: the strict argmax of the raw scores (-1 for a tie, which recognition counts
  // as an error), and the calibrated posterior the metrics were computed from (size classes).
  std::vector<int> predicted;
  std::vector<Eigen::VectorXd> posterior;
  // What that posterior was calibrated from, per fraction: the raw class scores (summed
  // log-likelihoods, nats; -inf for a class that ruled itself out), the distinct postures seen
  // and the motion's progress (the two calibration coordinates, prediction::CalibrationKey).
  std::vector<Eigen::VectorXd> scores;
  std::vector<int> postures;
  std::vector<double> progress;
  // Leave-one-out: the cross-fit fold whose calibration (fitted without it) made the posterior;
  // -1 in a holdout, whose calibration is the bundle's.
  int fold = -1;
};

// The result of an evaluation.
struct EvalResult {
  std::vector<FractionMetrics> rows;  // one per fraction
  // One per test trajectory, class by class in library order: what FractionMetrics summarise.
  std::vector<TrajectoryOutcome> outcomes;
  std::vector<std::string> class_names;  // the library's, in class order
  uint64_t seed = 0;  // EM seed of the class models (leave-one-out) or of the bundle (holdout)
  // Calibration fitted on all unwarped leave-one-out scores (what a bundle should store).
  prediction::Calibration calibration;
  // The classifier as evaluated, every measured field resolved (holdout: the bundle's).
  model::ClassifierConfig classifier;
  int classes = 0;
  int trajectories = 0;
  double seconds = 0.0;  // wall time
  // With EvalParams::keypoints: the fit's errors over every test trajectory.
  std::optional<KeypointFitSummary> keypoint_fit;
};

// Progress: `done` of `total` test trajectories scored.
using EvalProgress = std::function<void(int done, int total)>;

// The paper's Fig. 6 by exact leave-one-out: every trajectory is held out in turn, its class's
// GMM is refitted without it (warm-started from the full-library fit), the other classes keep
// their full fit, and the held-out trajectory is streamed posture by posture through a
// MotionClassifier (never told its length). Metrics per observed fraction. Throws
// std::invalid_argument for invalid params or a library with fewer than 2 classes or a class
// with fewer than 2 trajectories.
[[nodiscard]] EvalResult RunLeaveOneOut(const motion::MotionLibrary& library,
                                        const EvalParams& params,
                                        const EvalProgress& progress = nullptr);

// Evaluates a trained model on a library (class k of the library = class k of the model):
// every trajectory streamed through the model's classifier (model::ClassifierFromModel, untimed
// postures at the bundle's frame period); metrics per fraction. Only time_warp, threads and
// fractions of `params` are used. Throws
// std::invalid_argument when the class counts differ.
[[nodiscard]] EvalResult RunHoldout(const model::MotionModel& model,
                                    const motion::MotionLibrary& library, const EvalParams& params,
                                    const EvalProgress& progress = nullptr);

// The mean of evaluations that differ only in the EM seed (GmmFitParams::seed): every metric of
// a row is the mean over `runs`, and recognition_sd / _min / _max say how far the seeds spread;
// the calibration, settings and counts are the first run's, seconds their sum; of several runs
// the outcomes are left out (they are per seed: keep the runs for WriteOutcomesCsv); ece_null is
// the mean draw by draw (the draws line up across runs) and ece_p tests the mean ECE against it.
// One leave-one-out curve moves by 1-3 points with the seed on 200 trajectories, so a comparison
// between variants (or with a peer) smaller than that needs several seeds. Throws
// std::invalid_argument for no runs, or runs with different fractions, trajectory counts, classes
// or numbers of draws.
[[nodiscard]] EvalResult CombineSeeds(const std::vector<EvalResult>& runs);

// The calibration test of a whole curve: its worst ECE against the worst ECE over the rows of each
// perfectly calibrated draw (FractionMetrics::ece_null). Passing every fraction's own test is not
// the same thing: of 20 fractions one is expected below 0.05 by chance.
struct WorstEceTest {
  double worst_ece = 0.0;    // the largest ece of the rows
  double fraction = 0.0;     // the row's fraction
  std::vector<double> null;  // per draw, its largest ECE over the rows; ascending
  double p = 0.0;            // share of `null` at least worst_ece
};

// Throws std::invalid_argument for no rows, or rows without draws or with different numbers of
// them.
[[nodiscard]] WorstEceTest TestWorstEce(const EvalResult& result);

// Writes "fraction,recognition,ece,brier,nll,mean_confidence,trajectories,ece_floor,
// recognition_sd,recognition_min,recognition_max,seeds,ece_p" and one row per fraction.
void WriteCsv(const EvalResult& result, std::ostream& out);

// Writes "seed,class,trajectory,index,fraction,predicted,correct,confidence,p_true", one
// p_<class> column per class, "fold,postures,progress" and one score_<class> column per class,
// then one row per run, test trajectory and fraction in that order: where the curve's errors
// come from (which trajectories, confused with which class, and how confidently), and the raw
// scores and coordinates a calibration is fitted on. predicted is a class name, "tie" for a tie;
// probabilities have 6 significant digits, scores 10. Throws std::invalid_argument for
// runs with different classes or fractions.
void WriteOutcomesCsv(const std::vector<EvalResult>& runs, std::ostream& out);

// Optional reference curve drawn on the chart (e.g. the peer's published points).
struct ReferenceCurve {
  std::string label;
  std::vector<double> fractions;
  std::vector<double> recognition;  // in [0, 1]
};

// Writes an SVG line chart: recognition and ECE vs observed fraction, with axes, grid, labels
// and legend, plus the reference curves as markers; rows that average several seeds also get
// a shaded band from the lowest to the highest seed's recognition.
void WriteSvg(const EvalResult& result, const std::string& title,
              const std::vector<ReferenceCurve>& references, std::ostream& out);

}  // namespace foresight::eval
