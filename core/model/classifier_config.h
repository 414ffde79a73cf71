#pragma once

#include <vector>

#include "core/prediction/calibration.h"
#include "core/prediction/classifier.h"

namespace foresight::model {

// The DoF the online classifier takes relative to the motion's first posture by default: the
// pelvis translation (where the person stands is not the motion; docs/results.md, "Relative
// features").
[[nodiscard]] std::vector<int> DefaultRelativeDofs();

// The speed mixture's settings with its index rate left to be measured on the library (0).
[[nodiscard]] prediction::SpeedMixtureParams UnmeasuredSpeed();

// How a model's online classifier is fitted, scored and calibrated: the one set of choices that
// training (the CLI, the TrainModel RPC, the experiments) and leave-one-out evaluation share. A
// trained model stores it with every "0 = measured" field resolved (MeasureClassifier).
struct ClassifierConfig {
  // DoF (indices in [0, 12), increasing) the classifier sees relative to the motion's first
  // posture; empty = absolute postures, as the paper scores.
  std::vector<int> relative_dofs = DefaultRelativeDofs();
  // Phase feature units per training sample index of the classifier GMMs, >= 0; 0 = the
  // library's automatic scale (AutomaticTimeScale). The raw index measured 2-4 points better
  // (docs/results.md, "Classifier phase scale").
  double time_scale = 1.0;
  // Covariance floor of the classifier and hand GMMs' EM, squared DoF units, > 0 (sklearn's
  // reg_covar; docs/results.md, "Classifier covariance floor").
  double covariance_floor = 1e-4;
  // Experts scoring a class (phase chain, speed mixture or both).
  prediction::ScorerKind scorer = prediction::ScorerKind::kSpeedMixture;
  // Phase chain settings; nominal_postures 0 = measured on the library (the mean distinct
  // postures of a resampled training motion).
  prediction::PhaseChainParams chain{25, 1e-4, 0.0};
  // Speed mixture settings; index_rate 0 = measured on the library ((samples per trajectory - 1)
  // / mean motion duration, untimed motions at frame_period).
  prediction::SpeedMixtureParams speed = UnmeasuredSpeed();
  // Largest distance from the first posture of a mean training motion per posture, DoF units,
  // >= 0 (prediction::ClassifierModel::progress_step); 0 = measured on the library.
  double progress_step = 0.0;
  // Weight of the outlier Gaussian pooled from the classifier GMMs in every class's per-posture
  // likelihood (prediction::OutlierModel), in [0, 1); 0 = off. It bounds what one posture far
  // from every training motion costs a class (docs/results.md, "Outlier weight").
  double outlier_weight = 1e-8;
  // One outlier Gaussian per class (pooled over that class's GMM) instead of one for all.
  bool outlier_per_class = false;
  // Apply the outlier model to every speed hypothesis's density (true) or to a class's
  // speed-averaged increment (prediction::ClassifierModel::outlier_per_hypothesis).
  bool outlier_per_hypothesis = true;
  // Weight of the hand-displacement expert (prediction::ClassifierModel::companion), finite and
  // >= 0; 0 = off. The hand's path since the motion began is evidence the joint-angle GMM sees
  // only through Gaussians in angle space (docs/results.md, "Hand expert").
  double hand_weight = 0.5;
  // Gaussians per class of the hand expert's GMM, >= 1.
  int hand_components = 10;
  // Nominal frame period of untimed (index-only) motions, s, > 0: how long a training motion
  // lasts for the speed index rate, and the timestamps the calibration's streams get.
  double frame_period = 1.0 / 30.0;
  // Fit the posterior calibration on approximate leave-one-out scores of the training library
  // (model::CalibrateClassifier); false: the bundle serves the uncalibrated softmax.
  bool calibrate = true;
  // Knots of the piecewise calibration (prediction::FitCalibration), >= 1.
  int calibration_knots = 7;
  // What the calibration's knots are placed on: the motion's progress (which a slower motion
  // does not inflate) or the distinct-posture count.
  prediction::CalibrationKey calibration_key = prediction::CalibrationKey::kProgress;
  // What the calibration fit minimises (prediction::CalibrationLoss).
  prediction::CalibrationLoss calibration_loss = prediction::CalibrationLoss::kBrier;
};

// Throws std::invalid_argument naming the first field of `config` outside its range.
void ValidateClassifierConfig(const ClassifierConfig& config);

}  // namespace foresight::model
