#include "core/planning/robot_model.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "tests/testing/robots.h"

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;
using testing::Mount;
using testing::Pr2Model;

constexpr double kPi = 3.14159265358979323846;
constexpr double kShoulderZ = 0.790675;  // base_footprint -> torso_lift -> shoulder pan, torso 0
constexpr int kPr2Dof = 7;

Eigen::VectorXd Zero() { return Eigen::VectorXd::Zero(kPr2Dof); }

Eigen::Vector3d LinkPosition(const RobotModel& robot, const Eigen::VectorXd& q,
                             const std::string& link) {
  return robot.LinkPose(q, link).translation();
}

// ---- The URDF-built PR2 arm equals the compiled-in one it replaced ---------------------------

// tests/planning/data/README.md describes the files.
struct Pr2Reference {
  double x = 0, y = 0, yaw = 0, torso = 0;
  int configurations = 0;
  std::vector<std::string> frames;
  struct Sphere {
    std::string name, frame;
    Eigen::Vector3d p;
    double radius = 0;
    bool check_static = true;
  };
  std::vector<Sphere> spheres;
  std::vector<std::pair<std::string, Eigen::Vector3d>> points;
  std::vector<double> records;
};

Pr2Reference ReadReference() {
  const std::string dir = std::string(FORESIGHT_SOURCE_DIR) + "/tests/planning/data/";
  Pr2Reference r;
  std::ifstream txt(dir + "pr2_fk_reference.txt");
  std::string word;
  int count = 0;
  txt >> word >> word >> count;  // format line
  txt >> word >> r.x >> r.y >> r.yaw >> r.torso;
  txt >> word >> r.configurations;
  txt >> word >> count;
  for (int i = 0; i < count; ++i) txt >> word;
  txt >> word >> count;
  r.frames.resize(static_cast<size_t>(count));
  for (std::string& f : r.frames) txt >> f;
  txt >> word >> count;
  r.spheres.resize(static_cast<size_t>(count));
  for (Pr2Reference::Sphere& s : r.spheres) {
    int check = 0;
    txt >> s.name >> s.frame >> s.p.x() >> s.p.y() >> s.p.z() >> s.radius >> check;
    s.check_static = check != 0;
  }
  txt >> word >> count;
  r.points.resize(static_cast<size_t>(count));
  for (auto& [frame, p] : r.points) txt >> frame >> p.x() >> p.y() >> p.z();
  std::ifstream bin(dir + "pr2_fk_reference.bin", std::ios::binary);
  const size_t per = 7 + 7 * r.frames.size() + 3 * r.spheres.size();
  r.records.resize(per * static_cast<size_t>(r.configurations));
  bin.read(reinterpret_cast<char*>(r.records.data()),
           static_cast<std::streamsize>(r.records.size() * sizeof(double)));
  if (!txt || !bin) throw std::runtime_error("cannot read the PR2 reference data");
  return r;
}

TEST(Pr2FromUrdfTest, LinkPosesAndSphereCentresEqualTheCompiledInModel) {
  const Pr2Reference ref = ReadReference();
  ASSERT_EQ(ref.configurations, 2000);
  ASSERT_EQ(ref.frames.size(), 9u);
  const RobotModel robot = Pr2Model(ref.x, ref.y, ref.yaw, ref.torso);
  ASSERT_EQ(robot.dof(), kPr2Dof);
  // The same spheres, in the same order, on the same link frames.
  ASSERT_EQ(robot.spheres().size(), ref.spheres.size());
  std::map<std::string, const CollisionSphere*> by_name;
  for (const CollisionSphere& s : robot.spheres()) by_name[s.name] = &s;
  for (size_t i = 0; i < ref.spheres.size(); ++i) {
    const Pr2Reference::Sphere& e = ref.spheres[i];
    EXPECT_EQ(robot.spheres()[i].name, e.name) << i;
    ASSERT_TRUE(by_name.count(e.name)) << e.name;
    const CollisionSphere& s = *by_name[e.name];
    EXPECT_EQ(robot.frame_name(s.frame), e.frame) << e.name;
    EXPECT_LT((s.p_FC - e.p).norm(), 1e-12) << e.name;
    EXPECT_EQ(s.radius, e.radius) << e.name;
    EXPECT_EQ(s.check_static, e.check_static) << e.name;
  }
  // The same interference points.
  ASSERT_EQ(robot.points().size(), ref.points.size());
  for (size_t i = 0; i < ref.points.size(); ++i) {
    EXPECT_EQ(robot.frame_name(robot.points()[i].frame), ref.points[i].first) << i;
    EXPECT_LT((robot.points()[i].p_FP - ref.points[i].second).norm(), 1e-12) << i;
  }
  // The same forward kinematics, 2000 configurations, every link frame and sphere centre.
  const size_t per = 7 + 7 * ref.frames.size() + 3 * ref.spheres.size();
  FkWorkspace ws;
  Eigen::Matrix3Xd centres(3, static_cast<Eigen::Index>(robot.spheres().size()));
  double worst = 0.0;
  for (int c = 0; c < ref.configurations; ++c) {
    const double* rec = &ref.records[per * static_cast<size_t>(c)];
    const Eigen::Map<const Eigen::VectorXd> q(rec, kPr2Dof);
    for (size_t f = 0; f < ref.frames.size(); ++f) {
      const double* pose = rec + 7 + 7 * f;
      const Eigen::Vector3d p(pose[0], pose[1], pose[2]);
      const Eigen::Matrix3d R =
          Eigen::Quaterniond(pose[3], pose[4], pose[5], pose[6]).toRotationMatrix();
      const Eigen::Isometry3d X = robot.LinkPose(q, ref.frames[f]);
      worst = std::max(worst, (X.translation() - p).norm());
      worst = std::max(worst, (X.linear() - R).cwiseAbs().maxCoeff());
    }
    robot.ForwardKinematics(q, ws);
    robot.SphereCentresW(ws, centres);
    const double* c_W = rec + 7 + 7 * ref.frames.size();
    for (size_t s = 0; s < ref.spheres.size(); ++s) {
      const Eigen::Vector3d expected(c_W[3 * s], c_W[3 * s + 1], c_W[3 * s + 2]);
      worst = std::max(worst, (centres.col(static_cast<Eigen::Index>(s)) - expected).norm());
    }
  }
  EXPECT_LT(worst, 1e-9);
}

// models.md 1.2: "Zero-configuration joint positions in base_footprint", torso 0.
TEST(RobotModelTest, Pr2ZeroConfigurationMatchesUrdfTable) {
  const RobotModel robot = Pr2Model();
  const struct {
    const char* link;
    double x;
  } expected[] = {{"r_shoulder_pan_link", -0.05},  {"r_shoulder_lift_link", 0.05},
                  {"r_upper_arm_roll_link", 0.05}, {"r_elbow_flex_link", 0.45},
                  {"r_forearm_roll_link", 0.45},   {"r_wrist_flex_link", 0.771},
                  {"r_wrist_roll_link", 0.771},    {"r_gripper_tool_frame", 0.951}};
  for (const auto& e : expected) {
    const Eigen::Isometry3d X = robot.LinkPose(Zero(), e.link);
    EXPECT_NEAR(X.translation().x(), e.x, 1e-12) << e.link;
    EXPECT_NEAR(X.translation().y(), -0.188, 1e-12) << e.link;
    EXPECT_NEAR(X.translation().z(), kShoulderZ, 1e-12) << e.link;
    EXPECT_TRUE(X.linear().isIdentity(1e-15)) << e.link;
  }
  EXPECT_TRUE(robot.TipPose(Zero()).translation().isApprox(
      Eigen::Vector3d(0.951, -0.188, kShoulderZ), 1e-12));
  EXPECT_EQ(robot.frame_name(0), "base_footprint");
  EXPECT_EQ(robot.frame_name(7), "r_wrist_roll_link");
}

TEST(RobotModelTest, MountingMovesTheWholeArm) {
  const RobotModel robot = Pr2Model(1.0, 2.0, kPi / 2, 0.2);
  // Rz(pi/2) (0.951, -0.188, z) = (0.188, 0.951, z).
  const Eigen::Vector3d tool = robot.TipPose(Zero()).translation();
  EXPECT_NEAR(tool.x(), 1.0 + 0.188, 1e-12);
  EXPECT_NEAR(tool.y(), 2.0 + 0.951, 1e-12);
  EXPECT_NEAR(tool.z(), kShoulderZ + 0.2, 1e-12);
}

// Computed by hand: pan -pi/4 points the upper arm along (c, -c, 0), c = sqrt(1/2); the roll of
// +pi/2 turns the elbow axis from y to z; elbow flex -pi/2 then swings the forearm horizontally to
// Rz(-pi/4) Rx(pi/2) Ry(-pi/2) x = (-c, -c, 0).
TEST(RobotModelTest, HandComputedRotatedConfiguration) {
  const RobotModel robot = Pr2Model();
  Eigen::VectorXd q = Zero();
  q[0] = -kPi / 4;
  q[2] = kPi / 2;
  q[3] = -kPi / 2;
  const double c = std::sqrt(0.5);
  const Eigen::Vector3d elbow(-0.05 + 0.5 * c, -0.188 - 0.5 * c, kShoulderZ);
  const Eigen::Vector3d forearm_dir(-c, -c, 0.0);
  EXPECT_TRUE(LinkPosition(robot, q, "r_elbow_flex_link").isApprox(elbow, 1e-12));
  EXPECT_TRUE(
      LinkPosition(robot, q, "r_wrist_flex_link").isApprox(elbow + 0.321 * forearm_dir, 1e-12));
  const Eigen::Isometry3d tool = robot.TipPose(q);
  EXPECT_NEAR(tool.translation().x(), -0.05 + 0.5 * c - 0.501 * c, 1e-12);
  EXPECT_NEAR(tool.translation().y(), -0.188 - 0.5 * c - 0.501 * c, 1e-12);
  EXPECT_NEAR(tool.translation().z(), kShoulderZ, 1e-12);
  EXPECT_TRUE(tool.linear().col(0).isApprox(forearm_dir, 1e-12));
  q.setZero();
  q[3] = -kPi / 2;
  EXPECT_TRUE(robot.TipPose(q).translation().isApprox(
      Eigen::Vector3d(0.45, -0.188, kShoulderZ + 0.501), 1e-12));
}

TEST(RobotModelTest, RotationsStayOrthonormalAndRollsKeepTheirAxis) {
  const RobotModel robot = Pr2Model(0.3, -0.2, 0.7, 0.1);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  for (int trial = 0; trial < 50; ++trial) {
    Eigen::VectorXd q(kPr2Dof);
    for (int j = 0; j < kPr2Dof; ++j) q[j] = u(rng);
    FkWorkspace ws;
    robot.ForwardKinematics(q, ws);
    for (int f = 0; f < robot.num_frames(); ++f) {
      EXPECT_TRUE((ws.R_WF[f] * ws.R_WF[f].transpose()).isIdentity(1e-12));
      EXPECT_NEAR(ws.R_WF[f].determinant(), 1.0, 1e-12);
    }
    // With the wrist flex at 0 the forearm and wrist rolls spin the tool about its own line.
    q[5] = 0.0;
    const Eigen::Vector3d before = robot.TipPose(q).translation();
    q[4] += 1.0;
    q[6] -= 2.0;
    EXPECT_TRUE(robot.TipPose(q).translation().isApprox(before, 1e-12));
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
  const RobotModel robot = Pr2Model(0.3, -0.2, 0.7, 0.1);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-7.0, 7.0);
  for (int trial = 0; trial < 100; ++trial) {
    Eigen::VectorXd q(kPr2Dof);
    for (int j = 0; j < kPr2Dof; ++j) q[j] = u(rng);
    if (trial == 0) q[4] = 3e5;  // a continuous joint far from zero takes the slow path
    double s[kPr2Dof];
    double c[kPr2Dof];
    RobotModel::SinCos(q.data(), s, c, kPr2Dof);
    FkWorkspace a;
    FkWorkspace b;
    robot.ForwardKinematics(q, a);
    robot.ForwardKinematicsFromSinCos(q.data(), s, c, b);
    for (int f = 0; f < robot.num_frames(); ++f) {
      EXPECT_EQ(a.R_WF[f], b.R_WF[f]) << "frame " << f;
      EXPECT_EQ(a.p_WF[f], b.p_WF[f]) << "frame " << f;
    }
  }
}

TEST(RobotModelTest, Pr2JointsAndLimitsComeFromTheUrdf) {
  const RobotModel robot = Pr2Model();
  EXPECT_THAT(
      robot.joint_names(),
      ::testing::ElementsAre("r_shoulder_pan_joint", "r_shoulder_lift_joint",
                             "r_upper_arm_roll_joint", "r_elbow_flex_joint", "r_forearm_roll_joint",
                             "r_wrist_flex_joint", "r_wrist_roll_joint"));
  const Eigen::VectorXd& lo = robot.lower_limits();
  const Eigen::VectorXd& hi = robot.upper_limits();
  EXPECT_DOUBLE_EQ(lo[0], -2.2853981634);
  EXPECT_DOUBLE_EQ(hi[0], 0.714601836603);
  EXPECT_DOUBLE_EQ(lo[1], -0.5236);
  EXPECT_DOUBLE_EQ(hi[1], 1.3963);
  EXPECT_DOUBLE_EQ(lo[2], -3.9);
  EXPECT_DOUBLE_EQ(hi[2], 0.8);
  EXPECT_DOUBLE_EQ(lo[3], -2.3213);
  EXPECT_DOUBLE_EQ(hi[3], 0.0);
  EXPECT_DOUBLE_EQ(lo[5], -2.094);  // this file's value (the PR2 of before October 2010)
  EXPECT_DOUBLE_EQ(hi[5], 0.0);
  for (int j : {4, 6}) {
    EXPECT_TRUE(robot.is_continuous(j));
    EXPECT_EQ(lo[j], -std::numeric_limits<double>::infinity());
    EXPECT_EQ(hi[j], std::numeric_limits<double>::infinity());
  }
  EXPECT_DOUBLE_EQ(robot.velocity_limits()[0], 2.088);
  EXPECT_DOUBLE_EQ(robot.velocity_limits()[6], 3.6);
  // The PR2 file has no acceleration limits: the stated default, said so.
  for (const JointInfo& j : robot.joints()) {
    EXPECT_EQ(j.acceleration, RobotDescriptionParams{}.default_acceleration) << j.name;
    EXPECT_EQ(j.acceleration_source, "default") << j.name;
    EXPECT_EQ(j.velocity_source, "urdf") << j.name;
  }
  EXPECT_DOUBLE_EQ(robot.joints()[0].effort, 30.0);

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
  EXPECT_THAT(robot.DescribeLimitViolation(Eigen::VectorXd::Zero(6)), HasSubstr("expected 7"));
}

TEST(RobotModelTest, ContinuousJointsWrapAndUnwrap) {
  const RobotModel robot = Pr2Model();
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
  EXPECT_TRUE(
      robot.TipPose(goal).translation().isApprox(robot.TipPose(unwrapped).translation(), 1e-12));
}

TEST(RobotModelTest, Pr2SpheresCoverTheArmAndSitOnItsLinks) {
  const RobotModel robot = Pr2Model();
  FkWorkspace ws;
  robot.ForwardKinematics(Zero(), ws);
  Eigen::Matrix3Xd centres(3, static_cast<Eigen::Index>(robot.spheres().size()));
  robot.SphereCentresW(ws, centres);
  // Every point of the arm's centre line from the shoulder lift to the palm's end lies inside
  // some sphere at the zero configuration (beyond it the line runs between the fingers).
  for (double x = 0.05; x <= 0.90; x += 0.005) {
    const Eigen::Vector3d p(x, -0.188, kShoulderZ);
    bool covered = false;
    for (size_t i = 0; i < robot.spheres().size(); ++i) {
      if (robot.spheres()[i].link == "r_shoulder_pan_link") continue;
      covered = covered ||
                (centres.col(static_cast<Eigen::Index>(i)) - p).norm() <= robot.spheres()[i].radius;
    }
    EXPECT_TRUE(covered) << "arm line uncovered at x = " << x;
  }
  int total = 0;
  for (int f = 0; f < robot.num_frames(); ++f) {
    const auto [b, e] = robot.sphere_range(f);
    for (int i = b; i < e; ++i) EXPECT_EQ(robot.spheres()[static_cast<size_t>(i)].frame, f);
    total += e - b;
  }
  EXPECT_EQ(total, static_cast<int>(robot.spheres().size()));
  for (const CollisionSphere& s : robot.spheres()) {
    EXPECT_EQ(s.check_static, s.link != "r_shoulder_pan_link") << s.name;
  }
}

TEST(RobotModelTest, ReachBoxContainsEverySphereEverywhere) {
  const RobotModel robot = Pr2Model(0.5, -0.5, 2.0, 0.3);
  const Eigen::AlignedBox3d box = robot.ReachBoxW();
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-kPi, kPi);
  FkWorkspace ws;
  Eigen::Matrix3Xd centres(3, static_cast<Eigen::Index>(robot.spheres().size()));
  for (int trial = 0; trial < 200; ++trial) {
    Eigen::VectorXd q(kPr2Dof);
    for (int j = 0; j < kPr2Dof; ++j) q[j] = u(rng);
    robot.ForwardKinematics(q, ws);
    robot.SphereCentresW(ws, centres);
    for (size_t i = 0; i < robot.spheres().size(); ++i) {
      const double r = robot.spheres()[i].radius;
      const Eigen::Vector3d c = centres.col(static_cast<Eigen::Index>(i));
      EXPECT_TRUE(box.contains(c + Eigen::Vector3d::Constant(r)));
      EXPECT_TRUE(box.contains(c - Eigen::Vector3d::Constant(r)));
    }
  }
}

// The lever bound: a point of frame f moves at most sum_j Lever(j, f, |p|) |dq_j| when the
// configuration moves by dq (the bound the between-waypoint checks rely on).
TEST(RobotModelTest, LeverBoundsHowFarSpheresMove) {
  const RobotModel robot = Pr2Model(0.1, 0.2, 0.3, 0.1);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  std::uniform_real_distribution<double> step(-0.3, 0.3);
  FkWorkspace a, b;
  Eigen::Matrix3Xd ca(3, static_cast<Eigen::Index>(robot.spheres().size())), cb = ca;
  for (int trial = 0; trial < 300; ++trial) {
    Eigen::VectorXd q(kPr2Dof), dq(kPr2Dof);
    for (int j = 0; j < kPr2Dof; ++j) {
      q[j] = u(rng);
      dq[j] = step(rng);
    }
    robot.ForwardKinematics(q, a);
    robot.ForwardKinematics(q + dq, b);
    robot.SphereCentresW(a, ca);
    robot.SphereCentresW(b, cb);
    for (size_t i = 0; i < robot.spheres().size(); ++i) {
      const CollisionSphere& s = robot.spheres()[i];
      double bound = 0.0;
      for (int j = 0; j < s.frame; ++j)
        bound += robot.Lever(j, s.frame, s.p_FC.norm()) * std::abs(dq[j]);
      const double moved =
          (ca.col(static_cast<Eigen::Index>(i)) - cb.col(static_cast<Eigen::Index>(i))).norm();
      EXPECT_LE(moved, bound + 1e-12) << s.name;
    }
  }
}

TEST(RobotModelTest, RejectsAMountingThatIsNotRigid) {
  EXPECT_THROW(RobotModel(nullptr, Eigen::Isometry3d::Identity()), std::invalid_argument);
  Eigen::Isometry3d X = Mount(0.0, 0.0, 0.0);
  X.translation().x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT([&] { RobotModel r(testing::Pr2RightArm(), X); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("rigid")));
  Eigen::Isometry3d scaled = Mount(0.0, 0.0, 0.0);
  scaled.linear() *= 2.0;
  EXPECT_THROW(RobotModel(testing::Pr2RightArm(), scaled), std::invalid_argument);
  EXPECT_THROW((void)Pr2Model().LinkPose(Zero(), "l_shoulder_pan_link_nope"),
               std::invalid_argument);
}

// An independent chain of Eigen transforms built from the URDF joint table (models.md 1.2).
Eigen::Isometry3d ReferenceToolPose(double x, double y, double yaw, double torso,
                                    const Eigen::VectorXd& q) {
  const auto T = [](double a, double b, double c) {
    return Eigen::Isometry3d(Eigen::Translation3d(a, b, c));
  };
  const auto Rot = [](const Eigen::Vector3d& axis, double a) {
    return Eigen::Isometry3d(Eigen::AngleAxisd(a, axis));
  };
  const Eigen::Vector3d X = Eigen::Vector3d::UnitX(), Y = Eigen::Vector3d::UnitY(),
                        Z = Eigen::Vector3d::UnitZ();
  return T(x, y, 0) * Rot(Z, yaw) * T(0, 0, 0.051) * T(-0.05, 0, 0.739675 + torso) *
         T(0, -0.188, 0) * Rot(Z, q[0]) * T(0.1, 0, 0) * Rot(Y, q[1]) * Rot(X, q[2]) *
         T(0.4, 0, 0) * Rot(Y, q[3]) * Rot(X, q[4]) * T(0.321, 0, 0) * Rot(Y, q[5]) * Rot(X, q[6]) *
         T(0.18, 0, 0);
}

TEST(RobotModelTest, Pr2ForwardKinematicsMatchesAnIndependentTransformChain) {
  const RobotModel robot = Pr2Model(0.897, -0.549, -2.878921, 0.237);
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(-3.5, 3.5);
  for (int trial = 0; trial < 2000; ++trial) {
    Eigen::VectorXd q(kPr2Dof);
    for (int j = 0; j < kPr2Dof; ++j) q[j] = u(rng);
    if (trial % 10 == 0) q[6] += 4000.0;  // a continuous joint wound up many turns
    if (trial == 1) q.setConstant(1e6);   // beyond the fast sine's range
    const Eigen::Isometry3d expected = ReferenceToolPose(0.897, -0.549, -2.878921, 0.237, q);
    const Eigen::Isometry3d actual = robot.TipPose(q);
    EXPECT_LT((actual.translation() - expected.translation()).norm(), 1e-12) << q.transpose();
    EXPECT_LT((actual.linear() - expected.linear()).cwiseAbs().maxCoeff(), 1e-12);
  }
}

// ---- Other arms and joint kinds ---------------------------------------------------------------

// Forward kinematics as a plain product of the description's transforms.
Eigen::Isometry3d NaiveTip(const RobotDescription& d, const Eigen::Isometry3d& X_WB,
                           const Eigen::VectorXd& q) {
  Eigen::Isometry3d X = X_WB;
  for (int j = 0; j < d.dof(); ++j) {
    const ChainJoint& c = d.chain[static_cast<size_t>(j)];
    X = X * c.X_PJ;
    if (d.joints[static_cast<size_t>(j)].type == JointType::kPrismatic) {
      X = X * Eigen::Translation3d(q[j] * c.axis_J);
    } else {
      X = X * Eigen::AngleAxisd(q[j], c.axis_J);
    }
  }
  return X * d.X_FTip;
}

void ExpectFastFkMatchesNaive(const std::shared_ptr<const RobotDescription>& d, uint64_t seed) {
  const Eigen::Isometry3d X_WB =
      Mount(0.3, -0.4, 0.8, 0.72) * Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX());
  const RobotModel robot(d, X_WB);
  std::mt19937_64 rng(seed);
  for (int trial = 0; trial < 500; ++trial) {
    Eigen::VectorXd q(robot.dof());
    for (int j = 0; j < robot.dof(); ++j) {
      const double lo = std::isfinite(robot.lower_limits()[j]) ? robot.lower_limits()[j] : -kPi;
      const double hi = std::isfinite(robot.upper_limits()[j]) ? robot.upper_limits()[j] : kPi;
      q[j] = std::uniform_real_distribution<double>(lo, hi)(rng);
    }
    const Eigen::Isometry3d expected = NaiveTip(*d, X_WB, q);
    const Eigen::Isometry3d actual = robot.TipPose(q);
    ASSERT_LT((actual.translation() - expected.translation()).norm(), 1e-12) << d->name;
    ASSERT_LT((actual.linear() - expected.linear()).cwiseAbs().maxCoeff(), 1e-12) << d->name;
  }
}

TEST(RobotModelTest, SixAndSevenJointArmsFromTheirUrdfs) {
  if (testing::SharedRobotsDir().empty()) GTEST_SKIP() << "no ../shared/robots";
  const auto panda =
      testing::LoadRobot("package://drake_models/franka_description/urdf/panda_arm.urdf",
                         "panda_link0", "panda_link8");
  const auto ur3e =
      testing::LoadRobot("package://drake_models/ur_description/urdf/ur3e_cylinders_collision.urdf",
                         "ur_base_link", "ur_wrist_3_link");
  const auto iiwa = testing::LoadRobot(
      "package://drake_models/iiwa_description/urdf/iiwa14_primitive_collision.urdf", "iiwa_link_0",
      "iiwa_link_7");
  EXPECT_EQ(panda->dof(), 7);
  EXPECT_EQ(ur3e->dof(), 6);
  EXPECT_EQ(iiwa->dof(), 7);
  // Limits from the file, with its drake:acceleration.
  EXPECT_EQ(panda->joints[3].name, "panda_joint4");
  EXPECT_DOUBLE_EQ(panda->joints[3].lower, -3.0718);
  EXPECT_DOUBLE_EQ(panda->joints[3].upper, -0.0698);
  EXPECT_DOUBLE_EQ(panda->joints[3].velocity, 2.175);
  EXPECT_DOUBLE_EQ(panda->joints[3].acceleration, 12.5);
  EXPECT_EQ(panda->joints[3].acceleration_source, "urdf");
  EXPECT_DOUBLE_EQ(ur3e->joints[0].acceleration, 2.5);
  EXPECT_DOUBLE_EQ(ur3e->joints[0].velocity, 3.14);
  // The Panda's flange at the zero configuration: 0.088 m forward, 0.926 m up (the Franka
  // kinematics: 0.333 + 0.316 + 0.384 - 0.107).
  const RobotModel at_origin(panda, Eigen::Isometry3d::Identity());
  EXPECT_TRUE(at_origin.TipPose(Eigen::VectorXd::Zero(7))
                  .translation()
                  .isApprox(Eigen::Vector3d(0.088, 0.0, 0.926), 1e-9));
  for (const auto& d : {panda, ur3e, iiwa}) {
    ExpectFastFkMatchesNaive(d, 3);
    EXPECT_GT(d->spheres.size(), 5u) << d->name;
  }
}

// A synthetic arm with a prismatic joint, a continuous one, a skewed axis and rotated joint
// frames: every code path of the kinematics.
constexpr const char* kOddArm = R"(<?xml version="1.0"?>
<robot name="odd">
  <link name="base"/>
  <link name="a"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <link name="b"><collision><geometry><box size="0.1 0.05 0.2"/></geometry></collision></link>
  <link name="c"><collision><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.03" length="0.2"/></geometry></collision></link>
  <link name="d"/>
  <link name="tool"/>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="a"/><origin xyz="0 0 0.3" rpy="0.1 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-0.2" upper="0.4" velocity="0.5" effort="10"/>
  </joint>
  <joint name="skew" type="revolute">
    <parent link="a"/><child link="b"/><origin xyz="0.1 0 0" rpy="0 0.5 0.2"/>
    <axis xyz="0.6 0.8 0"/><limit lower="-2" upper="2" velocity="1" effort="10"/>
  </joint>
  <joint name="spin" type="continuous">
    <parent link="b"/><child link="c"/><origin xyz="0 0.2 0"/>
    <axis xyz="0 -1 0"/><limit velocity="2" effort="10"/>
  </joint>
  <joint name="bend" type="revolute">
    <parent link="c"/><child link="d"/><origin xyz="0 0 0.25" rpy="1.5707963 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="1" effort="10"/>
  </joint>
  <joint name="flange" type="fixed">
    <parent link="d"/><child link="tool"/><origin xyz="0 0 0.05" rpy="0 0 0.3"/>
  </joint>
</robot>)";

TEST(RobotModelTest, PrismaticContinuousAndSkewedJointsMatchTheNaiveProduct) {
  RobotSource source;
  source.urdf_text = kOddArm;
  source.base_link = "base";
  source.tip_link = "tool";
  const auto d =
      std::make_shared<const RobotDescription>(LoadRobotDescription(source, RobotSearchPath{}));
  ASSERT_EQ(d->dof(), 4);
  EXPECT_EQ(d->joints[0].type, JointType::kPrismatic);
  EXPECT_EQ(d->joints[2].type, JointType::kContinuous);
  ExpectFastFkMatchesNaive(d, 9);
  // Jacobian-free checks of the axes: moving the prismatic joint translates the tip along the
  // joint's world axis.
  const RobotModel robot(d, Eigen::Isometry3d::Identity());
  Eigen::VectorXd q = Eigen::VectorXd::Zero(4);
  FkWorkspace ws;
  robot.ForwardKinematics(q, ws);
  const Eigen::Vector3d axis = robot.JointAxisW(ws, 0);
  Eigen::VectorXd moved = q;
  moved[0] = 0.1;
  EXPECT_TRUE((robot.TipPose(moved).translation() - robot.TipPose(q).translation())
                  .isApprox(0.1 * axis, 1e-12));
}

}  // namespace
}  // namespace foresight::planning
