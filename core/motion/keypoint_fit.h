#pragma once

#include <Eigen/Core>
#include <array>
#include <optional>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "core/motion/human_model.h"
#include "core/motion/joint_set.h"
#include "core/motion/trajectory.h"

namespace foresight::motion {

// A posture of the human model (kHumanDof values, m / rad, HumanDof order), fixed size so that
// fitting allocates nothing.
using HumanPosture = Eigen::Matrix<double, kHumanDof, 1>;

// Per-DoF [low, high] range the fit keeps a posture within (m, rad, HumanDof order): the pelvis
// within the recordings' plausible range (ImplausibleReason), the lumbar joint within the Herakles
// limits (TorsoX +-45 deg, TorsoY -20..40 deg, TorsoZ +-45 deg), rArmTrans within -0.1..0.3 m
// (the recordings span -0.06..0.22), the elbow within 0..2.6 rad (a bent elbow and the same bend
// backwards with the upper arm rolled half a turn put the wrist in the same place; people bend
// forwards). Yaw and the shoulder are unbounded: any turn is a posture, and the fit follows the
// previous one continuously instead of wrapping.
[[nodiscard]] const std::array<std::pair<double, double>, kHumanDof>& DefaultFitRanges();

// The keypoints of `set` that a person `scale` times the model's size shows in posture q: each
// joint with a landmark at the landmark's position with confidence 1, the others at the origin
// with confidence 0. Throws std::invalid_argument as HumanModel::PointPositions.
[[nodiscard]] KeypointFrame RenderKeypoints(const HumanModel& model, const JointSet& set,
                                            const Eigen::Ref<const Eigen::VectorXd>& q,
                                            double scale = 1.0);

// What a body tracker adds to ideal keypoints: Gaussian noise of sd `noise_sd` (m) on every
// coordinate, and each keypoint missing (confidence 0) with probability `dropout`; every joint of
// the frame draws both, in column order. Throws std::invalid_argument for a negative or
// non-finite sd or a dropout outside [0, 1].
void PerturbKeypoints(double noise_sd, double dropout, std::mt19937_64& rng, KeypointFrame* frame);

// Acceleration sd per DoF of the fit's motion model (m/s^2, rad/s^2, HumanDof order): about the
// 90th percentile of the recorded motions' accelerations (iros8 and rafi8 at 30 frames per s).
[[nodiscard]] const std::array<double, kHumanDof>& DefaultAccelerationSd();

// How postures are fitted to keypoints: a damped Gauss-Newton (Levenberg-Marquardt) minimisation
// of sum_i w_i |p_i(q) - y_i|^2 / keypoint_sd^2 over the joints with a landmark (w_i = confidence
// * joint weight), projected onto `ranges`, plus, when `smooth`, the prior of a constant-velocity
// motion model (a Kalman filter over posture and velocity whose update is that minimisation):
// a pose is then the most likely posture given its keypoints and the person's motion so far.
struct KeypointFitParams {
  // Iteration cap of one minimisation, >= 1 (a warm start converges in 2-5).
  int max_iterations = 30;
  // Stop when a step moves the keypoints by less than this RMS, m, > 0.
  double tolerance = 1e-5;
  // A pose whose best fit leaves a larger confidence-weighted RMS residual (m) is not a posture of
  // the model: it is ignored. 0.1 m is several times what a tracker's noise leaves (a 0.015 m
  // sd leaves about 0.025) and far below a mismatched or corrupted skeleton's.
  double max_residual_rms = 0.10;
  // Keypoints (with a landmark and a confidence above 0) a pose needs to be fitted, >= 1.
  int min_keypoints = 4;
  // The person's size is estimated from the keypoints of this long after their first pose (s,
  // >= 0), then held.
  double body_scale_window = 1.0;
  // Range of body scales the estimate is held to (the model is a 1.87 m person).
  double min_body_scale = 0.7;
  double max_body_scale = 1.4;
  std::array<std::pair<double, double>, kHumanDof> ranges = DefaultFitRanges();
  // Filter the postures with the motion model (false: each frame fitted alone, warm-started).
  bool smooth = true;
  // The tracker's noise, sd per keypoint coordinate at confidence 1, m, > 0: how much the
  // keypoints weigh against the motion model.
  double keypoint_sd = 0.015;
  // How fast each DoF's velocity may change (m/s^2, rad/s^2, each > 0): larger follows faster
  // and smooths less.
  std::array<double, kHumanDof> acceleration_sd = DefaultAccelerationSd();
  // A gap longer than this between fitted frames (s, > 0) restarts the motion model from the
  // next fit (its velocity is forgotten).
  double max_gap = 0.5;
};

// Throws std::invalid_argument naming the field for a value outside its documented range.
void ValidateKeypointFitParams(const KeypointFitParams& params);

enum class KeypointFitStatus {
  kFitted,           // q is the fitted posture
  kTooFewKeypoints,  // fewer than min_keypoints usable keypoints: nothing was fitted
  kNoPostureFits,    // the best fit's residual exceeds max_residual_rms: the pose is ignored
};
[[nodiscard]] const char* ToString(KeypointFitStatus status);

struct KeypointFitResult {
  KeypointFitStatus status = KeypointFitStatus::kTooFewKeypoints;
  // The fitted posture (rArmTrans in the model's size); when not fitted, the best attempt
  // (kNoPostureFits) or zero (kTooFewKeypoints).
  HumanPosture q = HumanPosture::Zero();
  double residual_rms = 0.0;  // m, confidence-weighted over the keypoints used
  int keypoints = 0;          // keypoints used
  int iterations = 0;         // minimisation iterations, summed over every start
  bool cold_start = false;    // fitted from generic starts (no previous fit, or it failed)
  bool repeat = false;        // the frame repeated the last fitted one exactly
  double body_scale = 1.0;    // the person's size relative to the model used for this fit
};

// Fits the 12-DoF human model to one person's keypoint frames, one after another: warm-started
// from the previous fit, cold-started (several postures, the pelvis placed on the keypoints) for
// the first frame and whenever the warm start leaves a residual above the bound. Estimates the
// person's size over the first body_scale_window seconds unless it is given. Not thread-safe; one
// per tracked person. The hot path does not allocate.
class KeypointFitter {
 public:
  // `body_scale`: the person's size relative to the model, given (held, not estimated). Throws
  // std::invalid_argument for invalid params, an invalid joint set or a given scale outside
  // [min_body_scale, max_body_scale].
  KeypointFitter(const HumanModel& model, JointSet joints, KeypointFitParams params = {},
                 std::optional<double> body_scale = std::nullopt);

  // Fits the frame at time_s (s; frames in time order). A fitted frame becomes the next warm
  // start and (within the window) adds to the size estimate; any other leaves the state as it
  // was. A frame exactly like the last fitted one (a tracker repeating its last skeleton) gets
  // exactly the last fit again, so that it stays a repeat for the classifier. Throws
  // std::invalid_argument when the frame's shape does not match the joint set or holds a non-finite
  // value (ToKeypointFrame checks both).
  [[nodiscard]] KeypointFitResult Fit(double time_s, const KeypointFrame& frame);

  // The size used for the next fit (1 until an estimate exists).
  [[nodiscard]] double body_scale() const { return scale_; }
  // True once the size is given or its window has passed.
  [[nodiscard]] bool body_scale_settled() const { return scale_settled_; }
  // Whether a frame was fitted yet, and the last fitted posture (zero before the first).
  [[nodiscard]] bool has_fit() const { return has_fit_; }
  [[nodiscard]] const HumanPosture& last_fit() const { return last_q_; }
  [[nodiscard]] const JointSet& joints() const { return joints_; }
  [[nodiscard]] const KeypointFitParams& params() const { return params_; }
  [[nodiscard]] const HumanModel& model() const { return model_; }

 private:
  using Matrix12d = Eigen::Matrix<double, kHumanDof, kHumanDof>;
  using Vector24d = Eigen::Matrix<double, 2 * kHumanDof, 1>;
  using Matrix24d = Eigen::Matrix<double, 2 * kHumanDof, 2 * kHumanDof>;
  struct Minimum {
    HumanPosture q = HumanPosture::Zero();
    double cost = 0.0;       // the minimised objective (keypoints and prior)
    double data_cost = 0.0;  // sum_i w_i |p_i(q) - y_i|^2, m^2
    int iterations = 0;
  };
  // A Gaussian prior on the posture: mean and information (inverse covariance), or none.
  struct Prior {
    HumanPosture mean = HumanPosture::Zero();
    Matrix12d information = Matrix12d::Zero();
  };
  // Gathers the frame's usable keypoints into points_/targets_/weights_; returns their count.
  int Gather(const KeypointFrame& frame);
  // What this frame says about the person's size, summed over its keypoint pairs on one rigid
  // body (pair weight w): w |observed|^2, w |model|^2 and w times what unit noise variance adds to
  // |observed|^2; scale^2 = (first - noise variance * third) / second. Nullopt without such a
  // pair.
  struct ScaleSums {
    double observed = 0.0;
    double model = 0.0;
    double noise = 0.0;
  };
  std::optional<ScaleSums> FrameScale() const;
  // Levenberg-Marquardt from q0 with the gathered keypoints at `scale` and the prior (nullptr:
  // none).
  Minimum Minimise(const HumanPosture& q0, double scale, const Prior* prior);
  // The motion model: predicted to time_s (the prior of the next fit), restarted at a fit, and
  // updated by one.
  void Predict(double time_s, Prior* prior);
  void Restart(const HumanPosture& q, double scale, double time_s);
  void Correct(const HumanPosture& q, double scale, const Prior& prior, double time_s);
  // J^T W J / keypoint_sd^2 of the gathered keypoints at q: what they say about the posture.
  Matrix12d KeypointInformation(const HumanPosture& q, double scale);
  // A fit stopped at a straight elbow may have the bend on the wrong side: bending it backwards
  // would fit, and the same bend forwards needs the upper arm rolled half a turn. Tries that
  // roll and keeps the better fit (the roll within half a turn of `reference`).
  // With a prior (the motion model's), a flip frees the roll in the predicted model (the prior is
  // updated to match).
  void UnbendBackwards(double scale, double reference, Prior* prior, Minimum* m);
  static Prior PriorOf(const Vector24d& state, const Matrix24d& covariance);
  // The best of the generic starts.
  Minimum ColdStart(double scale);
  // The pelvis and heading of `q` placed on the trunk keypoints (a horizontal Procrustes fit; all
  // keypoints when fewer than two are on the trunk), for each heading worth trying.
  int PlaceOnKeypoints(const HumanPosture& q, double scale, std::array<HumanPosture, 4>* starts);
  // The arm of `q` (trunk fitted) turned to the observed elbow and forearm; false when the
  // keypoints hold no elbow and no other forearm point.
  bool AimArm(double scale, HumanPosture* q);
  double Cost(const HumanPosture& q, double scale);
  // The size the pooled sums give.
  double PooledScale() const;

  HumanModel model_;
  JointSet joints_;
  KeypointFitParams params_;
  std::vector<BodyPoint> landmark_of_joint_;  // per joint of the set (unused when not fitted)
  std::vector<int> fitted_joint_;             // joints with a landmark
  std::vector<bool> is_elbow_;                // per joint: its landmark is the right elbow

  // Gathered keypoints of the current frame (capacity = fitted joints).
  std::vector<BodyPoint> points_;
  Eigen::Matrix3Xd targets_;
  Eigen::VectorXd weights_;
  int used_ = 0;
  int elbow_ = -1;  // index of the gathered elbow keypoint, or -1
  Eigen::VectorXd saved_weights_;
  // Scratch of the minimisation.
  Eigen::Matrix3Xd p_;
  Eigen::Matrix<double, Eigen::Dynamic, kHumanDof> J_;

  HumanPosture last_q_ = HumanPosture::Zero();
  bool has_fit_ = false;
  // Motion model: posture and velocity (rows kHumanDof..: d/dt of each DoF), their covariance,
  // and the time of the last fit.
  Vector24d state_ = Vector24d::Zero();
  Matrix24d covariance_ = Matrix24d::Zero();
  double state_time_ = 0.0;
  Vector24d predicted_state_ = Vector24d::Zero();  // Predict's, for the frame being fitted
  Matrix24d predicted_covariance_ = Matrix24d::Zero();
  KeypointFitResult last_result_;
  KeypointFrame last_frame_;  // the last fitted frame, as given
  double scale_ = 1.0;
  bool scale_settled_ = false;
  std::optional<double> first_time_;
  // FrameScale's sums over the fitted frames of the window.
  double scale_numerator_ = 0.0;
  double scale_denominator_ = 0.0;
};

}  // namespace foresight::motion
