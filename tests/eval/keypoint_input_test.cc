// Evaluation through a body tracker's keypoints: rendering, perturbing and fitting test
// trajectories, and leave-one-out / holdout with keypoint input.
#include "core/eval/keypoint_input.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/eval/evaluation.h"
#include "core/model/training.h"
#include "core/motion/library.h"
#include "core/motion/synth.h"

namespace foresight::eval {
namespace {

// A small synthetic library: 3 classes of 6 human-like reaches (timed, ~50 Hz).
motion::MotionLibrary Library() {
  motion::SynthParams p;
  p.classes = 3;
  p.per_class = 6;
  p.seed = 4;
  return motion::SynthesizeLibrary(p);
}

EvalParams SmallParams() {
  EvalParams p;
  p.gmm.components = 4;
  p.gmm.seed = 2;
  p.calibration_folds = 3;
  p.classifier.hand_weight = 0.0;
  return p;
}

TEST(KeypointInput, ExactKeypointsFitBackToTheRecordedPostures) {
  const motion::HumanModel human;
  const motion::MotionLibrary lib = Library();
  KeypointInputParams k;
  k.estimate_body_scale = false;
  k.fit.smooth = false;  // the fit alone (the motion model lags a little behind exact keypoints)
  for (const motion::MotionClass& c : lib.classes) {
    const motion::Trajectory& t = c.trajectories.front();
    const KeypointTrajectory fit = FitThroughKeypoints(human, t, k, 1.0 / 30.0, 0);
    ASSERT_EQ(fit.fitted.size(), t.size());
    EXPECT_EQ(fit.fitted.time, t.time);
    EXPECT_EQ(fit.fitted.source, t.source);
    EXPECT_EQ(std::count(fit.accepted.begin(), fit.accepted.end(), true), t.size());
    ASSERT_EQ(fit.angle_error.cols(), t.size());
    EXPECT_LT(fit.angle_error.cwiseAbs().maxCoeff(), 1e-3);
    EXPECT_LT(*std::max_element(fit.hand_error.begin(), fit.hand_error.end()), 1e-4);
    EXPECT_EQ(fit.cold_starts, 1);
    // Unwrapped recorded angles come back unwrapped: the fits follow them continuously.
    EXPECT_LT((fit.fitted.q - t.q).cwiseAbs().maxCoeff(), 1e-3);
  }
}

TEST(KeypointInput, NoiseDropoutAndSizeAreDrawnPerStreamAndSummarised) {
  const motion::HumanModel human;
  const motion::MotionLibrary lib = Library();
  KeypointInputParams k;
  k.noise_sd = 0.015;
  k.dropout = 0.1;
  k.body_scale = 1.1;
  std::vector<KeypointTrajectory> fits;
  for (const motion::MotionClass& c : lib.classes) {
    for (std::size_t i = 0; i < 2; ++i) {
      fits.push_back(FitThroughKeypoints(human, c.trajectories[i], k, 1.0 / 30.0, fits.size()));
    }
  }
  // The same stream draws the same keypoints; another stream others.
  const KeypointTrajectory again =
      FitThroughKeypoints(human, lib.classes[0].trajectories[0], k, 1.0 / 30.0, 0);
  EXPECT_EQ(again.fitted.q, fits[0].fitted.q);
  const KeypointTrajectory other =
      FitThroughKeypoints(human, lib.classes[0].trajectories[0], k, 1.0 / 30.0, 99);
  EXPECT_NE(other.fitted.q, fits[0].fitted.q);

  const KeypointFitSummary s = SummariseKeypointFits(fits, k);
  EXPECT_GT(s.frames, 300);
  EXPECT_GT(s.accepted, 0.95 * s.frames);
  EXPECT_LE(s.accepted, s.frames);
  EXPECT_GE(s.cold_starts, 6);
  EXPECT_GT(s.angle_rms, 0.005);  // the noise shows
  EXPECT_LT(s.angle_rms, 0.3);
  EXPECT_GT(s.hand_p95, s.hand_p50);
  EXPECT_GE(s.hand_max, s.hand_p95);
  EXPECT_LT(s.hand_p95, 0.05);
  EXPECT_GT(s.residual_mean, 0.01);
  EXPECT_LT(s.residual_mean, 0.05);
  // The size is estimated from the first second.
  EXPECT_NEAR(s.body_scale_min, 1.1, 0.03);
  EXPECT_NEAR(s.body_scale_max, 1.1, 0.03);
  for (int d = 0; d < motion::kHumanDof; ++d) {
    if (!motion::IsAngleDof(d)) {
      EXPECT_EQ(s.angle_rms_per_dof(d), 0.0);
    }
  }
  EXPECT_THROW((void)SummariseKeypointFits({}, k), std::invalid_argument);
}

TEST(KeypointInput, LeaveOneOutThroughExactKeypointsMatchesAngleInput) {
  const motion::MotionLibrary lib = Library();
  EvalParams p = SmallParams();
  const EvalResult angles = RunLeaveOneOut(lib, p);
  EXPECT_FALSE(angles.keypoint_fit.has_value());
  p.keypoints = KeypointInputParams{};
  p.keypoints->estimate_body_scale = false;
  p.keypoints->fit.smooth = false;
  const EvalResult keypoints = RunLeaveOneOut(lib, p);
  ASSERT_TRUE(keypoints.keypoint_fit.has_value());
  EXPECT_LT(keypoints.keypoint_fit->angle_rms, 1e-3);
  // The calibration is fitted on the recorded postures either way.
  EXPECT_EQ(keypoints.calibration.log_scale, angles.calibration.log_scale);
  ASSERT_EQ(keypoints.rows.size(), angles.rows.size());
  for (std::size_t f = 0; f < angles.rows.size(); ++f) {
    EXPECT_NEAR(keypoints.rows[f].recognition, angles.rows[f].recognition, 1.0 / 18 + 1e-9)
        << "fraction " << angles.rows[f].fraction;
  }
}

TEST(KeypointInput, NoisyKeypointsReachTheClassifierInLeaveOneOutAndHoldout) {
  const motion::MotionLibrary lib = Library();
  EvalParams p = SmallParams();
  p.keypoints = KeypointInputParams{};
  p.keypoints->noise_sd = 0.02;
  p.keypoints->dropout = 0.2;
  const EvalResult loo = RunLeaveOneOut(lib, p);
  ASSERT_TRUE(loo.keypoint_fit.has_value());
  EXPECT_GT(loo.keypoint_fit->angle_rms, 0.005);
  EXPECT_EQ(loo.keypoint_fit->frames, [&] {
    int n = 0;
    for (const motion::MotionClass& c : lib.classes) {
      for (const motion::Trajectory& t : c.trajectories) n += t.size();
    }
    return n;
  }());
  model::TrainingParams tp;
  tp.gmm.components = 4;
  const std::shared_ptr<const model::MotionModel> m = model::TrainMotionModel(lib, tp);
  const EvalResult holdout = RunHoldout(*m, lib, p);
  ASSERT_TRUE(holdout.keypoint_fit.has_value());
  EXPECT_EQ(holdout.keypoint_fit->frames, loo.keypoint_fit->frames);
  // Same draws per test trajectory in both (the stream is the trajectory's place in the library).
  EXPECT_EQ(holdout.keypoint_fit->angle_rms, loo.keypoint_fit->angle_rms);
  EXPECT_GT(holdout.rows.back().recognition, 0.5);
}

TEST(KeypointInput, BadParamsAreRefused) {
  const motion::MotionLibrary lib = Library();
  EvalParams p = SmallParams();
  p.keypoints = KeypointInputParams{};
  p.keypoints->joint_set = "kinect_v1";
  EXPECT_THAT([&] { (void)RunLeaveOneOut(lib, p); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("kinect_v1")));
  p.keypoints = KeypointInputParams{};
  p.keypoints->dropout = 1.0;
  EXPECT_THROW((void)RunLeaveOneOut(lib, p), std::invalid_argument);
  p.keypoints = KeypointInputParams{};
  p.keypoints->noise_sd = -0.1;
  EXPECT_THROW((void)RunLeaveOneOut(lib, p), std::invalid_argument);
  p.keypoints = KeypointInputParams{};
  p.keypoints->body_scale = 2.0;
  EXPECT_THROW((void)RunLeaveOneOut(lib, p), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::eval
