#include "core/motion/keypoint_fit.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/motion/library.h"
#include "tests/testing/malloc_counter.h"

namespace foresight::motion {
namespace {

// Trajectories of a real library (rafi8: reach and return, the shoulder roll wrapping), or empty
// when the recordings are absent.
std::vector<Trajectory> RealTrajectories(const std::string& library, int count) {
  const std::string dir = std::string(FORESIGHT_DATA_DIR) + "/" + library;
  std::vector<Trajectory> out;
  if (!std::filesystem::exists(dir)) return out;
  const MotionLibrary lib = LoadLibrary(dir);
  for (const MotionClass& c : lib.classes) {
    for (std::size_t t = 0; t < c.trajectories.size() && static_cast<int>(out.size()) < count;
         t += 7) {
      out.push_back(c.trajectories[t]);
    }
  }
  return out;
}

// Largest distance between the landmarks of two postures of people of the given sizes, m.
double LandmarkDistance(const HumanModel& model, const Eigen::VectorXd& a, double scale_a,
                        const Eigen::VectorXd& b, double scale_b) {
  std::vector<BodyPoint> points;
  for (const std::string& n : HumanModel::LandmarkNames()) points.push_back(model.Landmark(n));
  Eigen::Matrix3Xd pa(3, static_cast<Eigen::Index>(points.size()));
  Eigen::Matrix3Xd pb(3, static_cast<Eigen::Index>(points.size()));
  model.PointPositions(a, scale_a, points, pa);
  model.PointPositions(b, scale_b, points, pb);
  return (pa - pb).colwise().norm().maxCoeff();
}

// Largest difference between two postures, angles compared modulo a turn.
double PostureDifference(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  double worst = 0.0;
  for (int d = 0; d < kHumanDof; ++d) {
    double diff = a(d) - b(d);
    if (IsAngleDof(d)) diff = std::remainder(diff, 2.0 * M_PI);
    worst = std::max(worst, std::abs(diff));
  }
  return worst;
}

// Each frame fitted alone (no motion model): what the kinematics alone recover.
KeypointFitParams Unfiltered() {
  KeypointFitParams p;
  p.smooth = false;
  return p;
}

// Frame times of a tracker at 30 frames per second, s.
double FrameTime(int i) { return i / 30.0; }

void AddNoise(KeypointFrame* frame, double sd, std::mt19937_64& rng) {
  std::normal_distribution<double> noise(0.0, sd);
  for (Eigen::Index j = 0; j < frame->p.cols(); ++j) {
    for (int c = 0; c < 3; ++c) frame->p(c, j) += noise(rng);
  }
}

TEST(KeypointFitTest, ExactKeypointsOfRealPosturesFitBackToThePosture) {
  const HumanModel model;
  for (const char* library : {"rafi8", "iros8"}) {
    const std::vector<Trajectory> trajectories = RealTrajectories(library, 8);
    ASSERT_FALSE(trajectories.empty()) << "recordings missing at " << FORESIGHT_DATA_DIR;
    for (const Trajectory& traj : trajectories) {
      KeypointFitter fitter(model, AzureKinectJointSet(), Unfiltered(), 1.0);
      for (int i = 0; i < traj.size(); i += 3) {
        const KeypointFrame frame = RenderKeypoints(model, AzureKinectJointSet(), traj.q.col(i));
        const KeypointFitResult fit = fitter.Fit(FrameTime(i), frame);
        ASSERT_EQ(fit.status, KeypointFitStatus::kFitted) << traj.source << " sample " << i;
        EXPECT_EQ(fit.cold_start, i == 0);
        EXPECT_EQ(fit.keypoints, 14);
        EXPECT_LT(fit.residual_rms, 1e-6) << traj.source << " sample " << i;
        EXPECT_LT(LandmarkDistance(model, fit.q, 1.0, traj.q.col(i), 1.0), 1e-5);
        // The same posture, not only the same landmarks: the classifier reads the angles.
        EXPECT_LT(PostureDifference(fit.q, traj.q.col(i)), 1e-3)
            << traj.source << " sample " << i << "\nfit  " << fit.q.transpose() << "\ntrue "
            << traj.q.col(i).transpose();
      }
    }
  }
}

TEST(KeypointFitTest, WarmStartsFollowAMotionInAFewIterations) {
  const HumanModel model;
  const std::vector<Trajectory> trajectories = RealTrajectories("rafi8", 8);
  ASSERT_FALSE(trajectories.empty());
  int frames = 0;
  int iterations = 0;
  for (const Trajectory& traj : trajectories) {
    KeypointFitter fitter(model, AzureKinectJointSet(), Unfiltered(), 1.0);
    for (int i = 0; i < traj.size(); ++i) {
      const KeypointFitResult fit =
          fitter.Fit(FrameTime(i), RenderKeypoints(model, AzureKinectJointSet(), traj.q.col(i)));
      ASSERT_EQ(fit.status, KeypointFitStatus::kFitted);
      if (i == 0) continue;
      EXPECT_FALSE(fit.cold_start) << traj.source << " sample " << i;
      // Continuous: the unwrapped shoulder roll is followed past +-pi, not wrapped back.
      EXPECT_LT((fit.q - traj.q.col(i)).cwiseAbs().maxCoeff(), 1e-3) << traj.source << " " << i;
      ++frames;
      iterations += fit.iterations;
    }
  }
  EXPECT_LT(static_cast<double>(iterations) / frames, 6.0);
}

TEST(KeypointFitTest, NoisyKeypointsLeaveAResidualNearTheNoise) {
  const HumanModel model;
  const std::vector<Trajectory> trajectories = RealTrajectories("iros8", 8);
  ASSERT_FALSE(trajectories.empty());
  const double sd = 0.015;
  // Per fitter kind (alone, filtered): hand error^2 and angle error^2 sums.
  double hand2[2] = {0.0, 0.0};
  double angle2[2] = {0.0, 0.0};
  int frames = 0;
  for (const Trajectory& traj : trajectories) {
    std::mt19937_64 rng(11);
    KeypointFitter alone(model, AzureKinectJointSet(), Unfiltered(), 1.0);
    KeypointFitter filtered(model, AzureKinectJointSet(), {}, 1.0);
    for (int i = 0; i < traj.size(); ++i) {
      KeypointFrame frame = RenderKeypoints(model, AzureKinectJointSet(), traj.q.col(i));
      AddNoise(&frame, sd, rng);
      for (int k = 0; k < 2; ++k) {
        const KeypointFitResult fit = (k == 0 ? alone : filtered).Fit(FrameTime(i), frame);
        ASSERT_EQ(fit.status, KeypointFitStatus::kFitted);
        // 14 keypoints x 3 coordinates, 12 DoF: the residual keeps most of the noise.
        EXPECT_GT(fit.residual_rms, 0.5 * sd * std::sqrt(3.0));
        EXPECT_LT(fit.residual_rms, 2.0 * sd * std::sqrt(3.0));
        hand2[k] += (model.HandPosition(fit.q) - model.HandPosition(traj.q.col(i))).squaredNorm();
        for (int d = 0; d < kHumanDof; ++d) {
          if (IsAngleDof(d)) {
            angle2[k] += std::pow(std::remainder(fit.q(d) - traj.q(d, i), 2 * M_PI), 2);
          }
        }
      }
      ++frames;
    }
  }
  // The fit pools the hand's keypoints with the arm's: better than one noisy keypoint (0.026 m).
  EXPECT_LT(std::sqrt(hand2[0] / frames), sd * std::sqrt(3.0));
  // The motion model removes more of the noise, from the angles most (the hand moves too fast
  // at 30 frames per second for much of its noise to be told from its motion).
  EXPECT_LT(hand2[1], hand2[0]);
  EXPECT_LT(angle2[1], 0.7 * angle2[0]);
}

TEST(KeypointFitTest, TheMotionModelFollowsExactKeypointsClosely) {
  const HumanModel model;
  const std::vector<Trajectory> trajectories = RealTrajectories("rafi8", 8);
  ASSERT_FALSE(trajectories.empty());
  double worst_landmark = 0.0;
  for (const Trajectory& traj : trajectories) {
    KeypointFitter fitter(model, AzureKinectJointSet(), {}, 1.0);
    for (int i = 0; i < traj.size(); ++i) {
      const KeypointFitResult fit =
          fitter.Fit(FrameTime(i), RenderKeypoints(model, AzureKinectJointSet(), traj.q.col(i)));
      ASSERT_EQ(fit.status, KeypointFitStatus::kFitted);
      worst_landmark =
          std::max(worst_landmark, LandmarkDistance(model, fit.q, 1.0, traj.q.col(i), 1.0));
    }
  }
  // Exact keypoints outweigh the prior: the lag it adds stays within a centimetre.
  EXPECT_LT(worst_landmark, 0.012);
}

TEST(KeypointFitTest, AGapRestartsTheMotionModel) {
  const HumanModel model;
  const std::vector<Trajectory> trajectories = RealTrajectories("iros8", 1);
  ASSERT_FALSE(trajectories.empty());
  const Trajectory& traj = trajectories[0];
  KeypointFitter fitter(model, AzureKinectJointSet(), {}, 1.0);
  for (int i = 0; i < 10; ++i) {
    (void)fitter.Fit(FrameTime(i), RenderKeypoints(model, AzureKinectJointSet(), traj.q.col(i)));
  }
  // After a second out of sight the person is somewhere else: the fit follows the keypoints,
  // not the old velocity.
  Eigen::VectorXd moved = traj.q.col(60);
  moved(0) += 0.5;
  const KeypointFitResult fit =
      fitter.Fit(FrameTime(10) + 1.0, RenderKeypoints(model, AzureKinectJointSet(), moved));
  ASSERT_EQ(fit.status, KeypointFitStatus::kFitted);
  EXPECT_LT(LandmarkDistance(model, fit.q, 1.0, moved, 1.0), 1e-4);
}

TEST(KeypointFitTest, OccludedAndMissingJointsAreLeftOut) {
  const HumanModel model;
  const JointSet& set = AzureKinectJointSet();
  const std::vector<Trajectory> trajectories = RealTrajectories("rafi8", 1);
  ASSERT_FALSE(trajectories.empty());
  const Eigen::VectorXd q = trajectories[0].q.col(50);
  KeypointFrame frame = RenderKeypoints(model, set, q);
  // Occluded joints keep a garbage position with confidence 0: it must not move the fit.
  for (const char* joint : {"HANDTIP_RIGHT", "HAND_RIGHT", "CLAVICLE_LEFT", "PELVIS"}) {
    frame.p.col(set.Find(joint)) = Eigen::Vector3d(5.0, -3.0, 2.0);
    frame.confidence(set.Find(joint)) = 0.0;
  }
  // So must unfitted joints (the legs), whatever their confidence.
  frame.p.col(set.Find("KNEE_LEFT")) = Eigen::Vector3d(9.0, 9.0, 9.0);
  frame.confidence(set.Find("KNEE_LEFT")) = 1.0;
  KeypointFitter fitter(model, set, {}, 1.0);
  const KeypointFitResult fit = fitter.Fit(0.0, frame);
  ASSERT_EQ(fit.status, KeypointFitStatus::kFitted);
  EXPECT_EQ(fit.keypoints, 10);
  EXPECT_LT(fit.residual_rms, 1e-6);
  EXPECT_LT(PostureDifference(fit.q, q), 1e-3);
}

TEST(KeypointFitTest, LowConfidenceKeypointsPullLess) {
  const HumanModel model;
  const JointSet& set = AzureKinectJointSet();
  const std::vector<Trajectory> trajectories = RealTrajectories("iros8", 1);
  ASSERT_FALSE(trajectories.empty());
  const Eigen::VectorXd q = trajectories[0].q.col(60);
  const int wrist = set.Find("WRIST_RIGHT");
  auto wrist_error = [&](double confidence) {
    KeypointFrame frame = RenderKeypoints(model, set, q);
    frame.p.col(wrist) += Eigen::Vector3d(0.0, 0.0, 0.06);  // a tracker's wrong wrist
    frame.confidence(wrist) = confidence;
    KeypointFitter fitter(model, set, {}, 1.0);
    const KeypointFitResult fit = fitter.Fit(0.0, frame);
    EXPECT_EQ(fit.status, KeypointFitStatus::kFitted);
    return LandmarkDistance(model, fit.q, 1.0, q, 1.0);
  };
  const double trusted = wrist_error(1.0);
  const double doubted = wrist_error(0.1);
  EXPECT_GT(trusted, 0.01);
  EXPECT_LT(doubted, 0.5 * trusted);
}

TEST(KeypointFitTest, FitsStayWithinTheJointRanges) {
  const HumanModel model;
  const JointSet& set = AzureKinectJointSet();
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-0.6, 0.6);
  const std::vector<Trajectory> trajectories = RealTrajectories("rafi8", 1);
  ASSERT_FALSE(trajectories.empty());
  KeypointFitParams params;
  params.max_residual_rms = 10.0;  // accept anything, to see where the fit ends up
  for (int trial = 0; trial < 20; ++trial) {
    KeypointFrame frame = RenderKeypoints(model, set, trajectories[0].q.col(0));
    // Arm keypoints thrown about: a bent-backwards elbow, a stretched arm.
    for (const char* joint : {"ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT"}) {
      frame.p.col(set.Find(joint)) += Eigen::Vector3d(u(rng), u(rng), u(rng));
    }
    KeypointFitter fitter(model, set, params, 1.0);
    const KeypointFitResult fit = fitter.Fit(0.0, frame);
    ASSERT_EQ(fit.status, KeypointFitStatus::kFitted);
    for (int d = 0; d < kHumanDof; ++d) {
      const auto [lo, hi] = params.ranges[static_cast<std::size_t>(d)];
      EXPECT_GE(fit.q(d), lo) << HumanDofNames()[d];
      EXPECT_LE(fit.q(d), hi) << HumanDofNames()[d];
    }
  }
}

TEST(KeypointFitTest, PosesNoPostureFitsAreRefusedAndLeaveTheState) {
  const HumanModel model;
  const JointSet& set = AzureKinectJointSet();
  const std::vector<Trajectory> trajectories = RealTrajectories("iros8", 1);
  ASSERT_FALSE(trajectories.empty());
  const Trajectory& traj = trajectories[0];
  KeypointFitter fitter(model, set);
  ASSERT_EQ(fitter.Fit(0.0, RenderKeypoints(model, set, traj.q.col(0))).status,
            KeypointFitStatus::kFitted);
  const HumanPosture before = fitter.last_fit();
  const double scale_before = fitter.body_scale();

  // The hand metres away from the body: no posture of the model reaches it.
  KeypointFrame far = RenderKeypoints(model, set, traj.q.col(1));
  far.p.col(set.Find("HANDTIP_RIGHT")) += Eigen::Vector3d(3.0, 0.0, 0.0);
  far.p.col(set.Find("HAND_RIGHT")) += Eigen::Vector3d(3.0, 0.0, 0.0);
  KeypointFitResult fit = fitter.Fit(0.02, far);
  EXPECT_EQ(fit.status, KeypointFitStatus::kNoPostureFits);
  EXPECT_GT(fit.residual_rms, fitter.params().max_residual_rms);
  EXPECT_EQ(fitter.last_fit(), before);
  EXPECT_EQ(fitter.body_scale(), scale_before);

  // Keypoints scattered over a room: nothing human.
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  KeypointFrame scattered = RenderKeypoints(model, set, traj.q.col(1));
  for (Eigen::Index j = 0; j < scattered.p.cols(); ++j) {
    scattered.p.col(j) = Eigen::Vector3d(u(rng), u(rng), u(rng));
  }
  EXPECT_EQ(fitter.Fit(0.04, scattered).status, KeypointFitStatus::kNoPostureFits);
  EXPECT_EQ(fitter.last_fit(), before);

  // Too few keypoints: nothing is fitted.
  KeypointFrame few = RenderKeypoints(model, set, traj.q.col(1));
  few.confidence.setZero();
  few.confidence(set.Find("WRIST_RIGHT")) = 1.0;
  few.confidence(set.Find("ELBOW_RIGHT")) = 1.0;
  fit = fitter.Fit(0.06, few);
  EXPECT_EQ(fit.status, KeypointFitStatus::kTooFewKeypoints);
  EXPECT_EQ(fit.keypoints, 2);
  EXPECT_EQ(fitter.last_fit(), before);

  // The next good frame is fitted from where the state was.
  fit = fitter.Fit(0.08, RenderKeypoints(model, set, traj.q.col(2)));
  EXPECT_EQ(fit.status, KeypointFitStatus::kFitted);
  EXPECT_FALSE(fit.cold_start);
}

TEST(KeypointFitTest, ATallerPersonsSizeIsEstimatedInTheFirstSecond) {
  const HumanModel model;
  const JointSet& set = AzureKinectJointSet();
  const std::vector<Trajectory> trajectories = RealTrajectories("iros8", 4);
  ASSERT_FALSE(trajectories.empty());
  std::mt19937_64 rng(17);
  for (const double true_scale : {0.9, 1.1}) {
    const Trajectory& traj = trajectories[true_scale > 1.0 ? 1 : 0];
    KeypointFitter fitter(model, set);
    EXPECT_FALSE(fitter.body_scale_settled());
    EXPECT_EQ(fitter.body_scale(), 1.0);
    double settled_at = -1.0;
    for (int i = 0; i < traj.size(); ++i) {
      const double t = 0.03 * i;  // 33 Hz: compound libraries are index-timed
      KeypointFrame frame = RenderKeypoints(model, set, traj.q.col(i), true_scale);
      AddNoise(&frame, 0.01, rng);
      const KeypointFitResult fit = fitter.Fit(t, frame);
      ASSERT_EQ(fit.status, KeypointFitStatus::kFitted) << i;
      if (fitter.body_scale_settled() && settled_at < 0.0) settled_at = t;
      if (i > 40) {
        EXPECT_LT(LandmarkDistance(model, fit.q, fit.body_scale, traj.q.col(i), true_scale), 0.1);
      }
    }
    EXPECT_NEAR(settled_at, 1.0, 0.031);
    EXPECT_NEAR(fitter.body_scale(), true_scale, 0.01 * true_scale);
  }
  // A given size is held.
  KeypointFitter given(model, set, {}, 1.2);
  EXPECT_TRUE(given.body_scale_settled());
  const KeypointFitResult fit =
      given.Fit(0.0, RenderKeypoints(model, set, trajectories[0].q.col(0), 1.2));
  EXPECT_EQ(fit.body_scale, 1.2);
  EXPECT_LT(fit.residual_rms, 1e-6);
  EXPECT_THROW(KeypointFitter(model, set, {}, 2.0), std::invalid_argument);
}

TEST(KeypointFitTest, Body25KeypointsAreFittedToo) {
  const HumanModel model;
  const JointSet& set = Body25JointSet();
  const std::vector<Trajectory> trajectories = RealTrajectories("rafi8", 4);
  ASSERT_FALSE(trajectories.empty());
  for (const Trajectory& traj : trajectories) {
    KeypointFitter fitter(model, set, Unfiltered(), 1.0);
    for (int i = 0; i < traj.size(); i += 5) {
      const KeypointFitResult fit =
          fitter.Fit(FrameTime(i), RenderKeypoints(model, set, traj.q.col(i)));
      ASSERT_EQ(fit.status, KeypointFitStatus::kFitted);
      EXPECT_EQ(fit.keypoints, 8);
      EXPECT_LT(fit.residual_rms, 1e-5);
      // Eight keypoints: the wrist and elbow fix the arm, the hand follows the forearm.
      EXPECT_LT((model.HandPosition(fit.q) - model.HandPosition(traj.q.col(i))).norm(), 1e-4);
    }
  }
}

// Under AddressSanitizer (which owns malloc) the fits still run and are checked, the count not.
TEST(KeypointFitTest, WarmFitsDoNotAllocate) {
  const HumanModel model;
  const JointSet& set = AzureKinectJointSet();
  const std::vector<Trajectory> trajectories = RealTrajectories("rafi8", 1);
  ASSERT_FALSE(trajectories.empty());
  const Trajectory& traj = trajectories[0];
  std::vector<KeypointFrame> frames;
  for (int i = 0; i < traj.size(); ++i) {
    frames.push_back(RenderKeypoints(model, set, traj.q.col(i)));
    if (i % 3 == 0) frames.back().confidence(set.Find("HAND_RIGHT")) = 0.0;
  }
  KeypointFitter fitter(model, set, {}, 1.0);
  ASSERT_EQ(fitter.Fit(0.0, frames[0]).status, KeypointFitStatus::kFitted);
  long allocations = 0;
  int fitted = 0;
  {
    const foresight::testing::MallocCounter counter;
    for (std::size_t i = 1; i < frames.size(); ++i) {
      const KeypointFitResult fit = fitter.Fit(FrameTime(static_cast<int>(i)), frames[i]);
      if (fit.status != KeypointFitStatus::kFitted) break;
      ++fitted;
    }
    allocations = counter.count();
  }
  EXPECT_GT(fitted, 0);
  if (foresight::testing::MallocCounter::supported()) {
    EXPECT_EQ(allocations, 0);
  }
}

TEST(KeypointFitTest, RepeatedFramesGetExactlyTheLastFit) {
  const HumanModel model;
  const JointSet& set = AzureKinectJointSet();
  const std::vector<Trajectory> trajectories = RealTrajectories("iros8", 1);
  ASSERT_FALSE(trajectories.empty());
  std::mt19937_64 rng(9);
  KeypointFrame a = RenderKeypoints(model, set, trajectories[0].q.col(10));
  AddNoise(&a, 0.01, rng);
  KeypointFrame b = RenderKeypoints(model, set, trajectories[0].q.col(11));
  AddNoise(&b, 0.01, rng);
  KeypointFitter fitter(model, set);
  const KeypointFitResult first = fitter.Fit(0.0, a);
  const KeypointFitResult again = fitter.Fit(0.03, a);
  EXPECT_TRUE(again.repeat);
  EXPECT_EQ(again.q, first.q);  // bit for bit: the classifier sees a repeat
  EXPECT_EQ(again.iterations, 0);
  const KeypointFitResult next = fitter.Fit(0.06, b);
  EXPECT_FALSE(next.repeat);
  EXPECT_NE(next.q, first.q);
  // A frame like an earlier (not the last) one is fitted afresh.
  EXPECT_FALSE(fitter.Fit(0.09, a).repeat);
}

TEST(KeypointFitTest, BadParamsAndFramesThrow) {
  const HumanModel model;
  const JointSet& set = AzureKinectJointSet();
  KeypointFitParams bad;
  bad.max_iterations = 0;
  EXPECT_THROW(KeypointFitter(model, set, bad), std::invalid_argument);
  bad = {};
  bad.ranges[4] = {1.0, -1.0};
  EXPECT_THROW(KeypointFitter(model, set, bad), std::invalid_argument);
  bad = {};
  bad.max_residual_rms = 0.0;
  EXPECT_THROW(KeypointFitter(model, set, bad), std::invalid_argument);
  KeypointFitter fitter(model, set);
  KeypointFrame wrong{Eigen::Matrix3Xd::Zero(3, 31), Eigen::VectorXd::Ones(31)};
  EXPECT_THROW((void)fitter.Fit(0.0, wrong), std::invalid_argument);
  KeypointFrame nan = RenderKeypoints(model, set, Eigen::VectorXd::Zero(kHumanDof));
  nan.p(0, 0) = std::nan("");
  EXPECT_THROW((void)fitter.Fit(0.0, nan), std::invalid_argument);
  EXPECT_FALSE(fitter.has_fit());
}

}  // namespace
}  // namespace foresight::motion
