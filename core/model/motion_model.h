#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "core/model/classifier_config.h"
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
  // GMM the online classifier scores with, over [scaled phase (ClassifierConfig::time_scale),
  // 12 DoF features] where the ClassifierConfig::relative_dofs are relative to each
  // trajectory's first posture.
  std::shared_ptr<const prediction::Gmm> classifier_gmm;
  // GMM of the classifier's hand-displacement expert, over [scaled phase (as classifier_gmm's),
  // prediction::HandDisplacementFeature] (4 dims); null when ClassifierConfig::hand_weight is 0.
  std::shared_ptr<const prediction::Gmm> hand_gmm;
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
  // How the online classifier was fitted and is scored, every measured field resolved.
  ClassifierConfig classifier;
  // Its posterior calibration; calibrated == false: the uncalibrated softmax.
  prediction::Calibration calibration;
};

// Largest voxel grid of a model: every session of the model holds a few floats per voxel (the
// predicted occupancy and its interference field), 64 MB each at this size.
inline constexpr double kMaxModelVoxels = 16777216.0;  // 2^24

// Throws std::invalid_argument when `grid` is invalid or has more than kMaxModelVoxels voxels.
void CheckModelGrid(const occupancy::GridSpec& grid);

// A trained model: immutable once built, shared across sessions as shared_ptr<const MotionModel>.
class MotionModel {
 public:
  // Throws std::invalid_argument when the parts are inconsistent (fewer than 2 classes, GMM
  // dimensions other than 1 + kHumanDof, a class without its classifier GMM or, with a hand
  // weight, its hand GMM, a classifier config with unresolved or invalid fields, swept volumes
  // on another grid, empty regressed motion) or the grid fails CheckModelGrid.
  MotionModel(ModelInfo info, const motion::HumanModelParams& human, occupancy::GridSpec grid,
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
