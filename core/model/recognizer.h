#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "core/model/classifier_config.h"
#include "core/model/motion_model.h"
#include "core/motion/library.h"
#include "core/motion/trajectory.h"
#include "core/prediction/calibration.h"
#include "core/prediction/classifier.h"
#include "core/prediction/gmm.h"

// The servable recognizer of a model: its online classifier built from the class GMMs and the
// stored ClassifierConfig, the calibration of that classifier's posterior, and the building
// blocks leave-one-out evaluation (core/eval) assembles its per-fold classifiers from.
namespace foresight::model {

// The observed fractions a calibration is fitted at and the tables report: 0.05, 0.10, ..., 1.00.
[[nodiscard]] std::vector<double> DefaultFractions();

// The EM settings of the classifier GMMs: `gmm`'s with the config's covariance floor.
[[nodiscard]] prediction::GmmFitParams ClassifierFitParams(prediction::GmmFitParams gmm,
                                                           const ClassifierConfig& config);
// The EM settings of the hand GMMs: the classifier GMMs' with the config's hand components.
[[nodiscard]] prediction::GmmFitParams HandFitParams(const prediction::GmmFitParams& gmm,
                                                     const ClassifierConfig& config);

// Appends the experts of one class (its classifier GMM `g`, over [phase, features]) to `cm`, as
// config.scorer asks: a phase chain and/or a speed mixture (one per class, in call order).
// time_scale: phase feature units per training sample index (> 0); phase_end: the phase of the
// last training sample (> 0). `config` must be resolved (measured fields > 0).
void AddExperts(const prediction::Gmm& g, const ClassifierConfig& config, double time_scale,
                double phase_end, prediction::ClassifierModel* cm);

// The outlier models over the classes' classifier GMMs (`joints`, class order): one pooled over
// every class, or one per class with config.outlier_per_class; empty with a weight of 0.
[[nodiscard]] std::vector<prediction::OutlierModel> OutlierModels(
    const std::vector<const prediction::Gmm*>& joints, const ClassifierConfig& config);

// The hand-displacement expert over the classes' hand GMMs (`gmms`, class order): a speed
// mixture each with half the posture experts' speed hypotheses (the hand's 3-D path recognises
// as well with 7 as with 13, docs/results.md "Hand expert"), with their outlier settings.
[[nodiscard]] std::shared_ptr<const prediction::ClassifierModel> HandCompanion(
    const std::vector<const prediction::Gmm*>& gmms, const ClassifierConfig& config,
    double time_scale, double phase_end);

// The classifier a trained model serves: the experts of its stored config per class from its
// classifier GMMs, its outlier models, its hand expert (hand_weight > 0) and its calibration.
[[nodiscard]] std::shared_ptr<const prediction::ClassifierModel> ClassifierFromModel(
    const MotionModel& model);

// Raw scores of one stream at each reported fraction of its length.
struct StreamScores {
  std::vector<Eigen::VectorXd> scores;  // per fraction, size C: summed log-likelihoods, nats
  std::vector<int> distinct;            // per fraction: distinct postures seen
  std::vector<double> progress;         // per fraction: MotionClassifier::progress()
  // The calibration coordinate of fraction f under `key`.
  [[nodiscard]] double Coordinate(size_t f, prediction::CalibrationKey key) const {
    return key == prediction::CalibrationKey::kProgress ? progress[f] : distinct[f];
  }
};

// Streams `t` posture by posture through a fresh classifier of `model` (untimed postures
// frame_period s apart) and records the scores when round(fraction * size) postures (at least 1)
// have been seen, for every fraction in (0, 1]. With `accepted` (one per posture), the postures
// it marks false are not fed (a refused keypoint fit) but still count towards the fractions.
[[nodiscard]] StreamScores StreamPrefixes(
    const std::shared_ptr<const prediction::ClassifierModel>& model, const motion::Trajectory& t,
    const std::vector<double>& fractions, double frame_period,
    const std::vector<bool>* accepted = nullptr);

// Appends one calibration sample per fraction of `stream` (true class `label`, keyed on `key`).
void AppendCalibrationSamples(const StreamScores& stream, int label, prediction::CalibrationKey key,
                              std::vector<prediction::CalibrationSample>* samples);

// The posterior calibration of `model`'s classifier (trained on `library`, class k = class k),
// fitted as its config says (knots, key, loss) on approximate leave-one-out scores of the
// library: each trajectory is scored by the classifier whose own class's classifier and hand
// GMMs have that trajectory's EM sufficient statistics removed (one M-step from the full fit),
// streamed at DefaultFractions(). Costs a few ms per trajectory instead of an EM refit. A model
// without a progress step is keyed on distinct postures. `threads` >= 1 score trajectories in
// parallel (the result does not depend on it). Throws std::invalid_argument when the class
// counts differ or a class has fewer than 2 trajectories.
[[nodiscard]] prediction::Calibration CalibrateClassifier(const MotionModel& model,
                                                          const motion::MotionLibrary& library,
                                                          int threads);

}  // namespace foresight::model
