#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "core/motion/human_model.h"
#include "core/motion/joint_set.h"
#include "core/motion/keypoint_fit.h"
#include "core/motion/library.h"
#include "core/motion/trajectory.h"

namespace foresight::eval {

// How an evaluation turns each test trajectory into what a body tracker would report and back:
// the human model's forward kinematics gives the joint set's keypoints of a person body_scale
// times the model's size, they are perturbed, fitted by motion::KeypointFitter frame by frame
// (as a session fits them) and the fits are streamed into the classifier.
struct KeypointInputParams {
  // Joint set of the keypoints: a built-in one (motion::BuiltinJointSetNames()).
  std::string joint_set = "azure_kinect";
  // Gaussian noise added to every keypoint coordinate, sd in m, [0, 1].
  double noise_sd = 0.0;
  // Probability that a keypoint is missing from a frame (confidence 0), [0, 1).
  double dropout = 0.0;
  // Every length of the person's body relative to the model's, within the fit's body-scale range.
  double body_scale = 1.0;
  // The fit estimates the person's size (true) or is given body_scale (false).
  bool estimate_body_scale = true;
  // Seed of the noise and dropout draws (each test trajectory draws its own stream from it).
  std::uint64_t seed = 1;
  motion::KeypointFitParams fit;
};

// Throws std::invalid_argument naming the field for a value outside its range or an unknown
// joint set.
void ValidateKeypointInputParams(const KeypointInputParams& params);

// One test trajectory through the keypoints.
struct KeypointTrajectory {
  // The fitted postures, one per posture of the input (a frame the fit refused keeps the
  // previous fit, or the first accepted one before any); times and source as the input's.
  motion::Trajectory fitted;
  std::vector<bool> accepted;  // per posture: the fit was accepted (what a session folds in)
  // Per accepted posture, in order: error of the fitted angles (the angle DoFs, wrapped to
  // +-pi) per DoF, rad (rows = kHumanDof, translations and rArmTrans left 0); distance between
  // the fitted and the true hand tip (each on its own person's size), m; the fit's residual, m.
  Eigen::MatrixXd angle_error;
  std::vector<double> hand_error;
  std::vector<double> residual;
  int cold_starts = 0;
  double body_scale = 1.0;  // the fitter's size at the end of the trajectory
};

// Renders `truth` (index-timed postures are frame_period s apart) as keypoint frames, perturbs
// them with a generator seeded by (params.seed, stream), and fits them. Throws
// std::invalid_argument for invalid params.
[[nodiscard]] KeypointTrajectory FitThroughKeypoints(const motion::HumanModel& human,
                                                     const motion::Trajectory& truth,
                                                     const KeypointInputParams& params,
                                                     double frame_period, std::uint64_t stream);

// Every trajectory of `library` through FitThroughKeypoints (trajectory k of the library, counted
// over the classes in order, draws stream k), the postures refused by the fit left out; as a
// team that records its classes with a tracker trains on them. *fits (optional) receives each
// trajectory's fit. Throws std::invalid_argument for invalid params or a trajectory of which
// fewer than 2 postures are fitted.
[[nodiscard]] motion::MotionLibrary FitLibraryThroughKeypoints(
    const motion::MotionLibrary& library, const KeypointInputParams& params, double frame_period,
    std::vector<KeypointTrajectory>* fits = nullptr);

// The fit's errors over the test trajectories of an evaluation.
struct KeypointFitSummary {
  KeypointInputParams params;
  int frames = 0;          // postures rendered
  int accepted = 0;        // fits accepted
  int cold_starts = 0;     // fits made from the generic starts
  double angle_rms = 0.0;  // over the angle DoFs of every accepted fit, rad
  // Per DoF (kHumanDof; 0 for the translations and rArmTrans), rad.
  Eigen::VectorXd angle_rms_per_dof = Eigen::VectorXd::Zero(motion::kHumanDof);
  double hand_rms = 0.0;        // m
  double hand_p50 = 0.0;        // m
  double hand_p95 = 0.0;        // m
  double hand_max = 0.0;        // m
  double residual_mean = 0.0;   // m
  double body_scale_min = 0.0;  // over the trajectories' final sizes
  double body_scale_max = 0.0;
};

// Pools `trajectories`. Throws std::invalid_argument for an empty list.
[[nodiscard]] KeypointFitSummary SummariseKeypointFits(
    const std::vector<KeypointTrajectory>& trajectories, const KeypointInputParams& params);

}  // namespace foresight::eval
