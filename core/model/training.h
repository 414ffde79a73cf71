#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/model/motion_model.h"
#include "core/motion/library.h"
#include "core/occupancy/grid_spec.h"
#include "core/occupancy/swept_volume.h"
#include "core/prediction/gmm.h"

namespace foresight::model {

// The DoF the online classifier takes relative to the motion's first posture by default: the
// pelvis translation (where the person stands is not the motion). Leave-one-out, recognition at
// 10/40/60/80% observed, measured with 5 speed hypotheses (the default is now 13, see
// SpeedMixtureParams): rafi8 24/70/86.5/88 (absolute 18.5/57/88/90), the synthetic library
// 21/45.5/59.5/83.5 (21/37/60/83), iros8 78/89/95.5/96.5 (84.5/93.5/97.5/97: its recordings
// start from a class-dependent standing place, a cue that would not carry over to another
// session). Adding the heading (PelvisRotZ) measured 1-3 points lower on all three.
[[nodiscard]] std::vector<int> DefaultRelativeDofs();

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
  // Fit a separate GMM per class for the online classifier (ClassModel::classifier_gmm) on the
  // features below; false: the classifier scores with the GMR GMM (no relative DoF).
  bool classifier_gmm = true;
  // DoF the online classifier sees relative to the motion's first posture.
  std::vector<int> classifier_relative_dofs = DefaultRelativeDofs();
  // Multiplier of the sample index in the classifier GMM's phase feature, > 0: the raw index
  // (the paper's time feature) measured 2-4 points better at recognition than the automatic
  // scale on rafi8 and iros8 leave-one-out.
  double classifier_time_scale = 1.0;
  // Covariance floor of the classifier GMM's EM, squared data units, > 0 (sklearn's reg_covar;
  // +5 points at 40% observed on rafi8 over the authors' 1e-5).
  double classifier_covariance_floor = 1e-4;
  // Weight of the classifier's hand-displacement expert (ClassifierSettings::hand_weight), >= 0;
  // > 0 (with classifier_gmm) also fits ClassModel::hand_gmm per class, like the classifier GMM
  // (same floor and phase feature). The joint-angle GMM sees where the hand goes only through
  // Gaussians in angle space; the hand's own path since the motion began adds that evidence.
  // Its score is tempered because it summarises the same postures rather than adding independent
  // ones. Leave-one-out recognition, mean over EM seeds (rafi8 8, iros8 4), 0 -> 0.5 at
  // 30/50/60/80/90/100% observed: rafi8 40.1/83.9/88.7/91.1/91.8/90.8 ->
  // 42.0/85.1/89.0/91.5/92.4/92.8, iros8 87.0/94.1/95.4/96.9/97.5/97.9 ->
  // 87.5/94.8/96.0/97.5/97.9/98.2 (`foresight eval loo --hand-weight W --seeds N`). On dumped
  // leave-one-out scores (4 seeds) weights 0.25-0.75 measured alike and 1 cost rafi8 0.5-1 point
  // at 60-75%.
  double classifier_hand_weight = 0.5;
  // Components of each class's hand GMM, >= 1: a path in 3-D needs fewer than a posture in
  // 12-D. 6, 10 and 20 recognise alike on rafi8 and iros8 (within 1 point from 40% observed,
  // 4 seeds).
  int classifier_hand_components = 10;
  // Nominal frame period of untimed (index-only) trajectories, s, > 0: how long a training
  // motion lasts when measuring the classifier's speed index rate.
  double frame_period = 1.0 / 30.0;
};

// Progress of a training run: `done` of `total` classes finished, `what` names the last one.
using TrainingProgress = std::function<void(int done, int total, const std::string& what)>;

// Trains one model per class of `library`. Throws std::invalid_argument for invalid params or a
// library the model cannot be trained on (fewer than 2 classes, a class with fewer postures
// than components).
[[nodiscard]] std::shared_ptr<const MotionModel> TrainMotionModel(
    const motion::MotionLibrary& library, const TrainingParams& params,
    const TrainingProgress& progress = nullptr);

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

// The classifier settings measured on a library: the speed mixture's index rate
// ((samples_per_trajectory - 1) / mean motion duration; untimed motions last (size - 1) *
// frame_period), the phase chain's nominal postures (mean distinct postures of a resampled
// training motion) and the progress step (mean largest distance of a resampled training motion
// from its first posture over its nominal postures minus one, DoF units); other fields default,
// uncalibrated. Throws std::invalid_argument for an empty library or motions of zero duration.
[[nodiscard]] ClassifierSettings MeasureClassifierSettings(const motion::MotionLibrary& library,
                                                           int samples_per_trajectory,
                                                           double frame_period);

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
