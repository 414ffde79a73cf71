#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/model/classifier_config.h"
#include "core/model/motion_model.h"
#include "core/motion/library.h"
#include "core/occupancy/grid_spec.h"
#include "core/occupancy/swept_volume.h"
#include "core/prediction/gmm.h"

namespace foresight::model {

// Settings of the offline training pipeline (paper sections III-A, IV-A..D).
struct TrainingParams {
  // EM settings per class (components = 20, the paper's value; seed; floor; tolerance).
  prediction::GmmFitParams gmm;
  // Postures per trajectory after uniform resampling in time; the GMM's time feature is the
  // resulting sample index 0..samples-1 (multiplied by time_scale).
  int samples_per_trajectory = 100;
  // Multiplier of the sample index in the GMM's time feature. 0 = automatic: chosen so the time
  // feature's spread equals the mean per-DoF spread of the library, so that time neither
  // dominates k-means nor vanishes from it.
  double time_scale = 0.0;
  // Configurations along the GMR-regressed motion (phase evenly spaced over 0..1).
  int regression_samples = 100;
  // Workspace voxel grid of the swept volumes (world = the library's recording frame). With
  // auto_grid, only grid.voxel_size is used and the bounds come from AutomaticGrid().
  occupancy::GridSpec grid;
  bool auto_grid = true;
  // Margin around the body in AutomaticGrid(), m.
  double auto_grid_margin = 0.15;
  // Swept-volume sampling (surface step 0.02 m; path subdivision).
  occupancy::SweptVolumeParams swept;
  // Human model the swept volumes are computed with.
  motion::HumanModelParams human;
  // Worker threads fitting classes in parallel; 0 = one per hardware core.
  int threads = 0;
  // The online classifier: its GMMs' features and floor, experts, hand expert and calibration.
  ClassifierConfig classifier;
  // Polled between classes, between the stages of a class and inside every EM fit (it becomes
  // each fit's GmmFitParams::cancel); when it reads true TrainMotionModel throws
  // foresight::Cancelled. Not owned; null = never.
  const std::atomic<bool>* cancel = nullptr;
};

// Progress of a training run: `done` of `total` classes finished, `what` names the last one.
using TrainingProgress = std::function<void(int done, int total, const std::string& what)>;

// Trains a servable model on `library`: one GMM, regressed motion and swept volume per class,
// the online classifier's GMMs (posture features and, with a hand weight, the hand's path) with
// its settings measured on the library (MeasureClassifier) and, unless
// params.classifier.calibrate is false, its posterior calibration (CalibrateClassifier, after
// the last class's progress call). Every caller that trains a model (the CLI, the TrainModel
// RPC, the experiments) calls this one. Throws std::invalid_argument for invalid params or a
// library the model cannot be trained on (fewer than 2 classes, a class with fewer postures
// than components, or with fewer than 2 trajectories when calibrating), and foresight::Cancelled
// once params.cancel reads true.
[[nodiscard]] std::shared_ptr<const MotionModel> TrainMotionModel(
    const motion::MotionLibrary& library, const TrainingParams& params,
    const TrainingProgress& progress = nullptr);

// An upper bound of the heap a TrainMotionModel run of `params` needs beyond the library itself,
// bytes, for a library whose class k holds trajectories_per_class[k] trajectories: each class's
// GMM fits work on trajectories x samples_per_trajectory columns (the data, its deduplicated
// copies, the responsibilities and k-means distances of K components), and `threads` classes
// are fitted at once. Checked against measured peaks in tests/model. Lets a service refuse a
// library before training it instead of running out of memory.
[[nodiscard]] double EstimateTrainingBytes(const std::vector<int64_t>& trajectories_per_class,
                                           const TrainingParams& params);

// The data one class's GMM is fitted on: rows = 1 + kHumanDof ([time feature; q]),
// cols = every posture of every trajectory after resampling to `samples_per_trajectory`
// (trajectory-major). The DoF listed in relative_dofs (indices in [0, kHumanDof)) are taken
// relative to each trajectory's first posture (the classifier's features).
[[nodiscard]] Eigen::MatrixXd ClassTrainingData(const motion::MotionClass& motion_class,
                                                int samples_per_trajectory, double time_scale,
                                                const std::vector<int>& relative_dofs = {});

// The data of one class's hand-displacement expert: rows = 4 ([time feature;
// prediction::HandDisplacementFeature of the posture in its trajectory]), the same columns as
// ClassTrainingData.
[[nodiscard]] Eigen::MatrixXd HandTrainingData(const motion::MotionClass& motion_class,
                                               int samples_per_trajectory, double time_scale);

// `config` with its "0 = measured" fields resolved on `library`: time_scale (AutomaticTimeScale),
// the speed mixture's index rate ((samples_per_trajectory - 1) / mean motion duration; untimed
// motions last (size - 1) * config.frame_period), the phase chain's nominal postures (mean
// distinct postures of a resampled training motion) and the progress step (mean largest distance
// of a resampled training motion from its first posture over its nominal postures minus one,
// DoF units). Throws std::invalid_argument for an empty library or motions of zero duration.
[[nodiscard]] ClassifierConfig MeasureClassifier(const motion::MotionLibrary& library,
                                                 int samples_per_trajectory,
                                                 const ClassifierConfig& config);

// The smallest grid of `voxel_size` voxels, aligned to multiples of voxel_size, that holds the
// human body (surface points of `human`) at every posture of `library`, plus `margin` metres on
// every side.
[[nodiscard]] occupancy::GridSpec AutomaticGrid(const motion::MotionLibrary& library,
                                                const motion::HumanModel& human, double voxel_size,
                                                double margin);

// The automatic time scale of TrainingParams::time_scale == 0 for `library`.
[[nodiscard]] double AutomaticTimeScale(const motion::MotionLibrary& library,
                                        int samples_per_trajectory);

}  // namespace foresight::model
