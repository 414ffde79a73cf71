#include "core/planning/robot_model.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;
constexpr double kShoulderZ = 0.790675;  // base_footprint -> torso_lift -> shoulder pan, torso 0

Eigen::VectorXd Zero() { return Eigen::VectorXd::Zero(kArmDof); }

Eigen::Vector3d FramePosition(const RobotModel& robot, const Eigen::VectorXd& q, ArmFrame f) {
  FkWorkspace ws;
  robot.ForwardKinematics(q, ws);
  return ws.p_WF[static_cast<int>(f)];
}

// models.md 1.2: "Zero-configuration joint positions in base_footprint", torso 0.
TEST(RobotModelTest, ZeroConfigurationMatchesUrdfTable) {
  const RobotModel robot(RobotPlacement{});
  FkWorkspace ws;
  robot.ForwardKinematics(Zero(), ws);
  const struct {
    ArmFrame frame;
    double x;
  } expected[] = {{ArmFrame::kShoulderPan, -0.05}, {ArmFrame::kShoulderLift, 0.05},
                  {ArmFrame::kUpperArmRoll, 0.05}, {ArmFrame::kElbowFlex, 0.45},
                  {ArmFrame::kForearmRoll, 0.45},  {ArmFrame::kWristFlex, 0.771},
                  {ArmFrame::kWristRoll, 0.771},   {ArmFrame::kToolFrame, 0.951}};
  for (const auto& e : expected) {
    const Eigen::Vector3d p = ws.p_WF[static_cast<int>(e.frame)];
    EXPECT_NEAR(p.x(), e.x, 1e-12) << RobotModel::frame_name(static_cast<int>(e.frame));
    EXPECT_NEAR(p.y(), -0.188, 1e-12) << RobotModel::frame_name(static_cast<int>(e.frame));
    EXPECT_NEAR(p.z(), kShoulderZ, 1e-12) << RobotModel::frame_name(static_cast<int>(e.frame));
    EXPECT_TRUE(ws.R_WF[static_cast<int>(e.frame)].isIdentity(1e-15));
  }
  const Eigen::Vector3d torso = ws.p_WF[static_cast<int>(ArmFrame::kTorsoLift)];
  EXPECT_TRUE(torso.isApprox(Eigen::Vector3d(-0.05, 0.0, kShoulderZ), 1e-12));
}

TEST(RobotModelTest, PlacementMovesTheWholeArm) {
  RobotPlacement placement;
  placement.x = 1.0;
  placement.y = 2.0;
  placement.yaw = kPi / 2;
  placement.torso = 0.2;
  const RobotModel robot(placement);
  // Rz(pi/2) (0.951, -0.188, z) = (0.188, 0.951, z).
  const Eigen::Vector3d tool = FramePosition(robot, Zero(), ArmFrame::kToolFrame);
  EXPECT_NEAR(tool.x(), 1.0 + 0.188, 1e-12);
  EXPECT_NEAR(tool.y(), 2.0 + 0.951, 1e-12);
  EXPECT_NEAR(tool.z(), kShoulderZ + 0.2, 1e-12);
}

// Computed by hand: pan -pi/4 points the upper arm along (c, -c, 0), c = sqrt(1/2); the roll of
// +pi/2 turns the elbow axis from y to z; elbow flex -pi/2 then swings the forearm horizontally to
// Rz(-pi/4) Rx(pi/2) Ry(-pi/2) x = (-c, -c, 0).
TEST(RobotModelTest, HandComputedRotatedConfiguration) {
  const RobotModel robot(RobotPlacement{});
  Eigen::VectorXd q = Zero();
  q[0] = -kPi / 4;
  q[2] = kPi / 2;
  q[3] = -kPi / 2;
  const double c = std::sqrt(0.5);
  FkWorkspace ws;
  robot.ForwardKinematics(q, ws);
  const Eigen::Vector3d elbow(-0.05 + 0.5 * c, -0.188 - 0.5 * c, kShoulderZ);
  const Eigen::Vector3d forearm_dir(-c, -c, 0.0);
  EXPECT_TRUE(ws.p_WF[static_cast<int>(ArmFrame::kElbowFlex)].isApprox(elbow, 1e-12));
  EXPECT_TRUE(
      ws.p_WF[static_cast<int>(ArmFrame::kWristFlex)].isApprox(elbow + 0.321 * forearm_dir, 1e-12));
  const Eigen::Vector3d tool = ws.p_WF[static_cast<int>(ArmFrame::kToolFrame)];
  EXPECT_NEAR(tool.x(), -0.05 + 0.5 * c - 0.501 * c, 1e-12);
  EXPECT_NEAR(tool.y(), -0.188 - 0.5 * c - 0.501 * c, 1e-12);
  EXPECT_NEAR(tool.z(), kShoulderZ, 1e-12);
  EXPECT_TRUE(ws.R_WF[static_cast<int>(ArmFrame::kToolFrame)].col(0).isApprox(forearm_dir, 1e-12));

  // Elbow flexed up instead (no roll): the forearm points straight up.
  q.setZero();
  q[3] = -kPi / 2;
  const Eigen::Vector3d up_tool = FramePosition(robot, q, ArmFrame::kToolFrame);
  EXPECT_TRUE(up_tool.isApprox(Eigen::Vector3d(0.45, -0.188, kShoulderZ + 0.501), 1e-12));
}

TEST(RobotModelTest, RotationsStayOrthonormalAndRollsKeepTheirAxis) {
  const RobotModel robot(RobotPlacement{0.3, -0.2, 0.7, 0.1});
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  for (int trial = 0; trial < 50; ++trial) {
    Eigen::VectorXd q(kArmDof);
    for (int j = 0; j < kArmDof; ++j) q[j] = u(rng);
    FkWorkspace ws;
    robot.ForwardKinematics(q, ws);
    for (int f = 0; f < kNumArmFrames; ++f) {
      EXPECT_TRUE((ws.R_WF[f] * ws.R_WF[f].transpose()).isIdentity(1e-12));
      EXPECT_NEAR(ws.R_WF[f].determinant(), 1.0, 1e-12);
    }
    // With the wrist flex at 0 the forearm and wrist rolls spin the tool about its own line.
    q[5] = 0.0;
    const Eigen::Vector3d before = FramePosition(robot, q, ArmFrame::kToolFrame);
    q[4] += 1.0;
    q[6] -= 2.0;
    EXPECT_TRUE(FramePosition(robot, q, ArmFrame::kToolFrame).isApprox(before, 1e-12));
  }
}

TEST(RobotModelTest, BatchedSinCosIsAccurateAndHandlesEveryRange) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-20.0, 20.0);
  std::vector<double> x(203);
  for (double& v : x) v = u(rng);
  // Quadrant boundaries, signed zeros, the slow path (|x| >= 1e5, infinities) and NaN.
  const std::vector<double> special = {0.0,
                                       -0.0,
                                       kPi / 4,
                                       -kPi / 4,
                                       kPi / 2,
                                       -kPi / 2,
                                       kPi,
                                       -kPi,
                                       1e5,
                                       -2e7,
                                       std::numeric_limits<double>::infinity(),
                                       std::numeric_limits<double>::quiet_NaN()};
  x.insert(x.begin() + 5, special.begin(), special.end());
  std::vector<double> s(x.size()), c(x.size());
  RobotModel::SinCos(x.data(), s.data(), c.data(), static_cast<int>(x.size()));
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i])) {
      EXPECT_TRUE(std::isnan(s[i]) && std::isnan(c[i])) << "x = " << x[i];
      continue;
    }
    EXPECT_NEAR(s[i], std::sin(x[i]), 4e-16 * std::max(1.0, std::abs(x[i]) / 8)) << "x = " << x[i];
    EXPECT_NEAR(c[i], std::cos(x[i]), 4e-16 * std::max(1.0, std::abs(x[i]) / 8)) << "x = " << x[i];
  }
}

TEST(RobotModelTest, ForwardKinematicsFromBatchedSinCosIsBitForBit) {
  const RobotModel robot(RobotPlacement{0.3, -0.2, 0.7, 0.1});
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-7.0, 7.0);
  for (int trial = 0; trial < 100; ++trial) {
    Eigen::VectorXd q(kArmDof);
    for (int j = 0; j < kArmDof; ++j) q[j] = u(rng);
    if (trial == 0) q[4] = 3e5;  // a continuous joint far from zero takes the slow path
    double s[kArmDof];
    double c[kArmDof];
    RobotModel::SinCos(q.data(), s, c, kArmDof);
    FkWorkspace a;
    FkWorkspace b;
    robot.ForwardKinematics(q, a);
    robot.ForwardKinematicsFromSinCos(s, c, b);
    for (int f = 0; f < kNumArmFrames; ++f) {
      EXPECT_EQ(a.R_WF[f], b.R_WF[f]) << "frame " << f;
      EXPECT_EQ(a.p_WF[f], b.p_WF[f]) << "frame " << f;
    }
  }
}

TEST(RobotModelTest, JointLimitsFollowTheUrdf) {
  const RobotModel robot(RobotPlacement{});
  const Eigen::VectorXd& lo = robot.lower_limits();
  const Eigen::VectorXd& hi = robot.upper_limits();
  EXPECT_NEAR(lo[0], -2.2854, 1e-4);
  EXPECT_NEAR(hi[0], 0.7146, 1e-4);
  EXPECT_DOUBLE_EQ(lo[1], -0.5236);
  EXPECT_DOUBLE_EQ(hi[1], 1.3963);
  EXPECT_DOUBLE_EQ(lo[2], -3.9);
  EXPECT_DOUBLE_EQ(hi[2], 0.8);
  EXPECT_DOUBLE_EQ(lo[3], -2.3213);
  EXPECT_DOUBLE_EQ(hi[3], 0.0);
  EXPECT_DOUBLE_EQ(lo[5], -2.18);
  EXPECT_DOUBLE_EQ(hi[5], 0.0);
  for (int j : {4, 6}) {
    EXPECT_TRUE(RobotModel::is_continuous(j));
    EXPECT_EQ(lo[j], -std::numeric_limits<double>::infinity());
    EXPECT_EQ(hi[j], std::numeric_limits<double>::infinity());
  }
  EXPECT_NEAR(robot.velocity_limits()[0], 2.088, 1e-12);
  EXPECT_NEAR(robot.velocity_limits()[6], 3.6, 1e-12);

  Eigen::VectorXd q = Zero();
  EXPECT_TRUE(robot.WithinLimits(q));  // the elbow and wrist upper limits are 0, inclusive
  q[4] = 40.0;                         // continuous: any finite value
  EXPECT_TRUE(robot.WithinLimits(q));
  EXPECT_TRUE(robot.DescribeLimitViolation(q).empty());
  q[3] = 0.01;
  EXPECT_FALSE(robot.WithinLimits(q));
  EXPECT_TRUE(robot.WithinLimits(q, 0.02));
  EXPECT_THAT(robot.DescribeLimitViolation(q), HasSubstr("r_elbow_flex_joint"));
  q[3] = 0.0;
  q[6] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(robot.WithinLimits(q));
  EXPECT_THAT(robot.DescribeLimitViolation(q), HasSubstr("not finite"));
}

TEST(RobotModelTest, ContinuousJointsWrapAndUnwrap) {
  const RobotModel robot(RobotPlacement{});
  Eigen::VectorXd q = Zero();
  q[0] = 0.5;  // not continuous: untouched
  q[4] = 3 * kPi + 0.25;
  q[6] = -kPi;
  const Eigen::VectorXd wrapped = robot.WrapContinuous(q);
  EXPECT_DOUBLE_EQ(wrapped[0], 0.5);
  EXPECT_NEAR(wrapped[4], -kPi + 0.25, 1e-12);
  EXPECT_NEAR(wrapped[6], kPi, 1e-12);  // (-pi, pi]
  Eigen::VectorXd reference = Zero();
  reference[4] = 3.0;
  Eigen::VectorXd goal = Zero();
  goal[4] = -3.0;  // 0.28 rad away the short way round
  const Eigen::VectorXd unwrapped = robot.UnwrapNear(goal, reference);
  EXPECT_NEAR(unwrapped[4], -3.0 + 2 * kPi, 1e-12);
  EXPECT_LE(std::abs(unwrapped[4] - reference[4]), kPi);
  // Forward kinematics does not care.
  EXPECT_TRUE(FramePosition(robot, goal, ArmFrame::kToolFrame)
                  .isApprox(FramePosition(robot, unwrapped, ArmFrame::kToolFrame), 1e-12));
}

TEST(RobotModelTest, SpheresCoverTheArmAndSitOnItsLinks) {
  const RobotModel robot(RobotPlacement{});
  ASSERT_GE(robot.spheres().size(), 23u);  // the SBPL model plus coverage spheres
  FkWorkspace ws;
  robot.ForwardKinematics(Zero(), ws);
  Eigen::Matrix3Xd centres(3, robot.spheres().size());
  robot.SphereCentresW(ws, centres);
  // Every point of the arm's centre line from the shoulder lift to the palm's end lies inside
  // some sphere at the zero configuration (beyond it the line runs between the fingers).
  for (double x = 0.05; x <= 0.90; x += 0.005) {
    const Eigen::Vector3d p(x, -0.188, kShoulderZ);
    bool covered = false;
    for (size_t i = 0; i < robot.spheres().size(); ++i) {
      if (robot.spheres()[i].frame == static_cast<int>(ArmFrame::kShoulderPan)) continue;
      covered = covered || (centres.col(i) - p).norm() <= robot.spheres()[i].radius;
    }
    EXPECT_TRUE(covered) << "arm line uncovered at x = " << x;
  }
  // Sorted by frame with consistent ranges.
  int total = 0;
  for (int f = 0; f < kNumArmFrames; ++f) {
    const auto [b, e] = robot.sphere_range(f);
    for (int i = b; i < e; ++i) EXPECT_EQ(robot.spheres()[i].frame, f);
    total += e - b;
  }
  EXPECT_EQ(total, static_cast<int>(robot.spheres().size()));
  // ua3 sits on the elbow.
  for (size_t i = 0; i < robot.spheres().size(); ++i) {
    if (robot.spheres()[i].name == "ua3") {
      EXPECT_TRUE(centres.col(i).isApprox(Eigen::Vector3d(0.45, -0.188, kShoulderZ), 1e-12));
    }
  }
  // Only the shoulder-pan sphere is excluded from static checks.
  for (const CollisionSphere& s : robot.spheres()) {
    EXPECT_EQ(s.check_static, s.frame != static_cast<int>(ArmFrame::kShoulderPan)) << s.name;
  }
}

TEST(RobotModelTest, InterferencePointsIncludeSphereCentresAndLinkAxes) {
  const RobotModel robot(RobotPlacement{});
  EXPECT_GT(robot.points().size(), robot.spheres().size() + 15);
  FkWorkspace ws;
  robot.ForwardKinematics(Zero(), ws);
  Eigen::Matrix3Xd points(3, robot.points().size());
  robot.PointsW(ws, points);
  // The tool frame origin is sampled.
  bool has_tool = false;
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    has_tool =
        has_tool || (points.col(i) - Eigen::Vector3d(0.951, -0.188, kShoulderZ)).norm() < 1e-12;
  }
  EXPECT_TRUE(has_tool);
}

TEST(RobotModelTest, ReachBoxContainsEverySphereEverywhere) {
  const RobotModel robot(RobotPlacement{0.5, -0.5, 2.0, 0.3});
  const Eigen::AlignedBox3d box = robot.ReachBoxW();
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-kPi, kPi);
  FkWorkspace ws;
  Eigen::Matrix3Xd centres(3, robot.spheres().size());
  for (int trial = 0; trial < 200; ++trial) {
    Eigen::VectorXd q(kArmDof);
    for (int j = 0; j < kArmDof; ++j) q[j] = u(rng);
    robot.ForwardKinematics(q, ws);
    robot.SphereCentresW(ws, centres);
    for (size_t i = 0; i < robot.spheres().size(); ++i) {
      const double r = robot.spheres()[i].radius;
      EXPECT_TRUE(box.contains(centres.col(i) + Eigen::Vector3d::Constant(r)));
      EXPECT_TRUE(box.contains(centres.col(i) - Eigen::Vector3d::Constant(r)));
    }
  }
}

TEST(RobotModelTest, RejectsBadPlacement) {
  RobotPlacement p;
  p.torso = 0.5;
  EXPECT_THAT([&] { RobotModel r(p); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("torso 0.5")));
  p.torso = 0.1;
  p.yaw = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(RobotModel r(p), std::invalid_argument);
  RobotModelParams params;
  params.finger_angle = 1.0;
  EXPECT_THROW(RobotModel r(RobotPlacement{}, params), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::planning

namespace foresight::planning {
namespace {

// An independent chain of Eigen transforms built from the URDF joint table (models.md 1.2).
Eigen::Isometry3d ReferenceToolPose(const RobotPlacement& placement, const Eigen::VectorXd& q) {
  const auto T = [](double x, double y, double z) {
    return Eigen::Isometry3d(Eigen::Translation3d(x, y, z));
  };
  const auto Rot = [](const Eigen::Vector3d& axis, double a) {
    return Eigen::Isometry3d(Eigen::AngleAxisd(a, axis));
  };
  const Eigen::Vector3d X = Eigen::Vector3d::UnitX(), Y = Eigen::Vector3d::UnitY(),
                        Z = Eigen::Vector3d::UnitZ();
  return T(placement.x, placement.y, 0) * Rot(Z, placement.yaw) * T(0, 0, 0.051) *
         T(-0.05, 0, 0.739675 + placement.torso) * T(0, -0.188, 0) * Rot(Z, q[0]) * T(0.1, 0, 0) *
         Rot(Y, q[1]) * Rot(X, q[2]) * T(0.4, 0, 0) * Rot(Y, q[3]) * Rot(X, q[4]) * T(0.321, 0, 0) *
         Rot(Y, q[5]) * Rot(X, q[6]) * T(0.18, 0, 0);
}

TEST(RobotModelTest, ForwardKinematicsMatchesAnIndependentTransformChain) {
  const RobotPlacement placement{0.897, -0.549, -2.878921, 0.237};
  const RobotModel robot(placement);
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(-3.5, 3.5);
  for (int trial = 0; trial < 2000; ++trial) {
    Eigen::VectorXd q(kArmDof);
    for (int j = 0; j < kArmDof; ++j) q[j] = u(rng);
    if (trial % 10 == 0) q[6] += 4000.0;  // a continuous joint wound up many turns
    if (trial == 1) q.setConstant(1e6);   // beyond the fast sine's range
    const Eigen::Isometry3d expected = ReferenceToolPose(placement, q);
    const Eigen::Isometry3d actual = robot.FramePose(q, ArmFrame::kToolFrame);
    EXPECT_LT((actual.translation() - expected.translation()).norm(), 1e-12) << q.transpose();
    EXPECT_LT((actual.linear() - expected.linear()).cwiseAbs().maxCoeff(), 1e-12);
  }
}

}  // namespace
}  // namespace foresight::planning
