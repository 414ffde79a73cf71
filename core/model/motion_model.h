#pragma once

#include <Eigen/Core>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/motion/human_model.h"
#include "core/occupancy/grid_spec.h"
#include "core/occupancy/swept_volume.h"
#include "core/prediction/calibration.h"
#include "core/prediction/classifier.h"
#include "core/prediction/gmm.h"

namespace foresight::model {

// What training measured for one class.
struct ClassTrainingStats {
  int trajectories_used = 0;     // trajectories the GMM was fitted on
  int trajectories_skipped = 0;  // corrupt trajectories the loader left out of this class
  int samples = 0;               // postures fitted (before duplicate collapsing)
  int unique_samples = 0;        // distinct postures after collapsing exact repeats
  int em_iterations = 0;
  bool converged = false;  // EM stopped on the tolerance, not the iteration cap
  // Mean log-likelihood per posture of the training data, in [sample index 0..S-1, 12 DoF]
  // units (nats), comparable across time scalings.
  double mean_log_likelihood = 0.0;
  double fit_seconds = 0.0;  // wall time of this class's GMM fit
};

// One motion class: its GMM over [scaled phase, 12 DoF], the representative motion regressed from
// it by GMR, and the voxels the human body sweeps along that motion.
struct ClassModel {
  std::string name;
  std::shared_ptr<const prediction::Gmm> gmm;
  // GMR mean motion, rows = kHumanDof, cols = regression samples (phase 0..1 evenly spaced).
  Eigen::MatrixXd regressed_q;
  std::shared_ptr<const occupancy::SweptVolume> swept_volume;
  ClassTrainingStats stats;
  // GMM the online classifier scores with, over [scaled phase, 12 DoF features] where the
  // ClassifierSettings::relative_dofs are relative to each trajectory's first posture; null =
  // the classifier scores with `gmm` (no relative DoF; bundles from before the features).
  std::shared_ptr<const prediction::Gmm> classifier_gmm;
  // GMM of the classifier's hand-displacement companion, over [scaled phase (as
  // classifier_gmm's), prediction::HandDisplacementFeature] (4 dims); null = none (bundles from
  // before it, or trained with ClassifierSettings::hand_weight 0).
  std::shared_ptr<const prediction::Gmm> hand_gmm;
};

// Settings of the online classifier (core/prediction/classifier.h) of a model: measured by
// `foresight train` on its library (speed index rate, nominal postures) with the posterior
// calibration fitted by leave-one-out there (or by `foresight eval loo --calibrate`).
struct ClassifierSettings {
  prediction::PhaseChainParams chain;
  prediction::Calibration calibration;
  // Experts scoring a class. Bundles written before the speed mixture existed read as
  // kPhaseChain (what they were calibrated for).
  prediction::ScorerKind scorer = prediction::ScorerKind::kSpeedMixture;
  prediction::SpeedMixtureParams speed;
  // DoF the classifier sees relative to the motion's first posture (ClassifierModel); non-empty
  // only with a classifier_gmm in every class.
  std::vector<int> relative_dofs;
  // Phase feature units per training sample index of the classifier GMMs, > 0; 0 = the model's
  // time_scale (the classifier scores with the GMR GMMs).
  double time_scale = 0.0;
  // Largest distance from the first posture of a mean training motion per posture, DoF units,
  // >= 0 (prediction::ClassifierModel::progress_step); 0 = unknown (bundles from before it).
  double progress_step = 0.0;
  // Weight of the outlier Gaussian pooled from the classifier GMMs in every class's per-posture
  // likelihood (prediction::OutlierModel), in [0, 1); 0 = off, what bundles from before it read
  // as. It bounds how far below the outlier Gaussian's density (by log w, -18.4 nats at 1e-8)
  // one posture can pull a class: a tracking glitch, or a detail of this person no training
  // motion showed, costs every class about the same instead of hundreds of nats. Leave-one-out
  // recognition at 60/70/80/100% observed, off -> 1e-8 per hypothesis: rafi8 87/87/89/89.5 ->
  // 89/90.5/91.5/92.5 (1.33x the duration: 87/-/88/87 -> 90/90/91/90.5; 0.75x: 87/-/90/90.5 ->
  // 89.5/90.5/91/91.5), iros8 95.5/95.5/97/97.5 -> 95.5/95.5/97/98. It costs the synthetic
  // library (Gaussian sensor noise and no glitches, so a wrong class's far postures are real
  // evidence there) 0.5 at 80% and 2 at 100% (93 -> 91); 1e-12 costs it 1 point at 90% only
  // but gives back 0.5-1 point on rafi8; 1e-10 is no better than either.
  double outlier_weight = 1e-8;
  // One outlier Gaussian per class (pooled over that class's classifier GMM) instead of one
  // pooled over every class.
  bool outlier_per_class = false;
  // Apply the outlier model to every speed hypothesis's per-posture density (true), or to the
  // class's speed-averaged increment (false: a glitch still reweights and prunes the true
  // class's hypotheses, and most of the gain is lost: rafi8 88/90/90.5 at 60/80/100% at 1e-12).
  // (prediction::ClassifierModel::outlier_per_hypothesis.)
  bool outlier_per_hypothesis = true;
  // Weight of the hand-displacement companion expert (prediction::ClassifierModel::companion:
  // a speed mixture per class over [phase, HandDisplacementFeature] from ClassModel::hand_gmm,
  // with the outlier settings above), finite and >= 0; 0 = off, what bundles from before it
  // read as; > 0 needs a hand_gmm in every class. TrainingParams::classifier_hand_weight says
  // why and how much.
  double hand_weight = 0.0;
};

// Provenance and settings of a trained model, stored in the bundle.
struct ModelInfo {
  std::string library_path;  // where the training library was read from
  bool synthetic = false;    // trained on a `foresight synth` library
  uint64_t seed = 0;         // EM seed
  int components = 0;        // Gaussians per class
  double covariance_floor = 0.0;
  int samples_per_trajectory = 0;  // postures per trajectory after resampling (time index range)
  // Time feature = sample index (0..samples_per_trajectory-1) * time_scale.
  double time_scale = 1.0;
  double surface_step = 0.0;  // m, human surface sampling step of the swept volumes
  std::string created_utc;    // ISO 8601
  double training_seconds = 0.0;
  // Online classifier settings; absent (older bundles, or never calibrated) = an uncalibrated
  // posterior with default chain settings.
  std::optional<ClassifierSettings> classifier;
};

// A trained model: immutable once built, shared across sessions as shared_ptr<const MotionModel>.
class MotionModel {
 public:
  // Throws std::invalid_argument when the parts are inconsistent (fewer than 2 classes, GMM
  // dimensions other than 1 + kHumanDof, swept volumes on another grid, empty regressed motion).
  MotionModel(ModelInfo info, motion::HumanModelParams human, occupancy::GridSpec grid,
              std::vector<ClassModel> classes);

  const ModelInfo& info() const { return info_; }
  const motion::HumanModel& human_model() const { return human_; }
  const occupancy::GridSpec& grid() const { return grid_; }
  const std::vector<ClassModel>& classes() const { return classes_; }
  int num_classes() const { return static_cast<int>(classes_.size()); }

 private:
  ModelInfo info_;
  motion::HumanModel human_;
  occupancy::GridSpec grid_;
  std::vector<ClassModel> classes_;
};

}  // namespace foresight::model
