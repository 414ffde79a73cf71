#include "core/motion/human_model.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace foresight::motion {
namespace {

constexpr double kTol = 1e-12;

Eigen::VectorXd Zero() { return Eigen::VectorXd::Zero(kHumanDof); }

double& At(Eigen::VectorXd& q, HumanDof d) { return q(static_cast<int>(d)); }

// Distance from p to the segment [a, b].
double SegmentDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                       const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (p - (a + t * ab)).norm();
}

// A configuration drawn uniformly within (a little beyond) the recorded ranges.
Eigen::VectorXd RandomPosture(std::mt19937_64& rng) {
  static const double kLo[kHumanDof] = {-0.5,  -2.2, 0.6,  0.9,  -0.1, -0.1,
                                        -0.05, 0.5,  -0.5, -2.0, 0.07, 0.0};
  static const double kHi[kHumanDof] = {0.0, -1.5, 0.8, 2.6, 0.4,  0.3,
                                        0.1, 1.8,  1.0, 0.7, 0.13, 1.2};
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Eigen::VectorXd q(kHumanDof);
  for (int d = 0; d < kHumanDof; ++d) q(d) = kLo[d] + (kHi[d] - kLo[d]) * u(rng);
  return q;
}

// The 12 DoF of row `row` (0-based) of a 13-column compound file, or false if absent.
bool ReadCompoundRow(const std::string& path, int row, Eigen::VectorXd* q) {
  std::ifstream in(path);
  if (!in) return false;
  std::string line;
  for (int i = 0; i <= row; ++i) {
    if (!std::getline(in, line)) return false;
  }
  std::stringstream fields(line);
  std::string field;
  std::vector<double> values;
  while (std::getline(fields, field, ',')) values.push_back(std::stod(field));
  if (values.size() != 1 + kHumanDof) return false;
  *q = Eigen::Map<const Eigen::VectorXd>(values.data() + 1, kHumanDof);
  return true;
}

TEST(HumanModelTest, ZeroPosePutsJointsAtTheModelPoints) {
  const HumanModel model;
  const HumanModelParams& p = model.params();
  const std::vector<Eigen::Vector3d> j = model.JointPositions(Zero());
  ASSERT_EQ(j.size(), HumanModel::JointNames().size());
  EXPECT_TRUE(j[0].isZero(kTol));
  EXPECT_TRUE(j[1].isApprox(p.p_PL, kTol));
  EXPECT_TRUE(j[2].isApprox(p.p_PN, kTol));
  EXPECT_TRUE(j[3].isApprox(p.p_PS, kTol));
  EXPECT_TRUE(j[4].isApprox(p.p_PE, kTol));
  EXPECT_TRUE(j[5].isApprox(p.p_PW, kTol));
  // T-pose: the hand continues the forearm along -y, hand_length past the wrist.
  const Eigen::Vector3d hand = p.p_PW + p.hand_length * (p.p_PW - p.p_PE).normalized();
  EXPECT_TRUE(j[6].isApprox(hand, kTol));
  EXPECT_TRUE(model.HandPosition(Zero()).isApprox(hand, kTol));
  EXPECT_LT(hand.y(), -0.85);  // right arm along -y
}

TEST(HumanModelTest, PelvisTranslationAndYawMoveTheWholeBodyRigidly) {
  const HumanModel model;
  Eigen::VectorXd q = Zero();
  At(q, HumanDof::kPelvisTransX) = 1.0;
  At(q, HumanDof::kPelvisTransY) = 2.0;
  At(q, HumanDof::kPelvisTransZ) = 0.5;
  At(q, HumanDof::kPelvisRotZ) = M_PI / 2;
  const std::vector<Eigen::Vector3d> j0 = model.JointPositions(Zero());
  const std::vector<Eigen::Vector3d> j = model.JointPositions(q);
  for (std::size_t i = 0; i < j.size(); ++i) {
    // Yaw by +90 degrees maps (x, y, z) to (-y, x, z).
    const Eigen::Vector3d expected(1.0 - j0[i].y(), 2.0 + j0[i].x(), 0.5 + j0[i].z());
    EXPECT_TRUE(j[i].isApprox(expected, 1e-12)) << HumanModel::JointNames()[i];
  }
  // The right shoulder, by hand: (-0.0112, -0.23982, 0.428571) -> (1.23982, 1.9888, 0.928571).
  EXPECT_NEAR(j[3].x(), 1.23982, 1e-12);
  EXPECT_NEAR(j[3].y(), 1.9888, 1e-12);
  EXPECT_NEAR(j[3].z(), 0.928571, 1e-12);
}

TEST(HumanModelTest, NinetyDegreeShoulderXPutsTheArmDown) {
  const HumanModel model;
  Eigen::VectorXd q = Zero();
  At(q, HumanDof::kShoulderX) = M_PI / 2;
  const std::vector<Eigen::Vector3d> j = model.JointPositions(q);
  const HumanModelParams& p = model.params();
  // Rx(90 deg) maps (x, y, z) to (x, -z, y) about the shoulder.
  const Eigen::Vector3d d = p.p_PE - p.p_PS;
  const Eigen::Vector3d elbow = p.p_PS + Eigen::Vector3d(d.x(), -d.z(), d.y());
  EXPECT_TRUE(j[4].isApprox(elbow, 1e-12));
  EXPECT_NEAR(j[4].z(), p.p_PS.z() - 0.2066, 1e-3);
  EXPECT_NEAR(j[4].y(), p.p_PS.y(), 2e-3);
  // Wrist and hand tip hang below, nearly vertically.
  EXPECT_NEAR(j[5].z(), j[4].z() - 0.2506, 2e-3);
  EXPECT_NEAR(j[6].z(), j[5].z() - p.hand_length, 2e-3);
  EXPECT_NEAR(j[6].x(), p.p_PS.x(), 0.01);
  EXPECT_NEAR(j[6].y(), p.p_PS.y(), 0.02);
}

TEST(HumanModelTest, ShoulderAxesComposeInChainOrder) {
  const HumanModel model;
  const HumanModelParams& p = model.params();
  // X then Z: down, then swung forward: Rx(90) Rz(90) maps -y to +x. (Z then X would point down.)
  Eigen::VectorXd q = Zero();
  At(q, HumanDof::kShoulderX) = M_PI / 2;
  At(q, HumanDof::kShoulderZ) = M_PI / 2;
  std::vector<Eigen::Vector3d> j = model.JointPositions(q);
  const double upper = (p.p_PE - p.p_PS).norm();
  const Eigen::Vector3d arm = (j[4] - j[3]) / upper;
  EXPECT_GT(arm.x(), 0.99) << arm.transpose();
  // rShoulderY turns about -y (the arm's own axis at zero pose): with the elbow at 90 degrees
  // the forearm points forward; turning +90 degrees about -y sends +x to +z.
  q = Zero();
  At(q, HumanDof::kElbowZ) = M_PI / 2;
  At(q, HumanDof::kShoulderY) = M_PI / 2;
  j = model.JointPositions(q);
  const Eigen::Vector3d forearm = (j[5] - j[4]).normalized();
  EXPECT_GT(forearm.z(), 0.99) << forearm.transpose();
  // The elbow stays within its 4.5 mm offset from the -y axis through the shoulder.
  EXPECT_LT((j[4] - p.p_PE).norm(), 0.01);
}

TEST(HumanModelTest, TorsoTurnsAboutTheLumbarPointAndLeavesThePelvis) {
  const HumanModel model;
  const HumanModelParams& p = model.params();
  Eigen::VectorXd q = Zero();
  At(q, HumanDof::kTorsoY) = 0.3;  // forward lean: Ry(0.3) sends +z towards +x
  const std::vector<Eigen::Vector3d> j = model.JointPositions(q);
  EXPECT_TRUE(j[1].isApprox(p.p_PL, kTol));
  const Eigen::Vector3d n = p.p_PN - p.p_PL;
  const Eigen::Vector3d neck =
      p.p_PL + Eigen::Vector3d(n.x() * std::cos(0.3) + n.z() * std::sin(0.3), n.y(),
                               -n.x() * std::sin(0.3) + n.z() * std::cos(0.3));
  EXPECT_TRUE(j[2].isApprox(neck, 1e-12));
  EXPECT_GT(j[2].x(), p.p_PN.x() + 0.1);
  const std::vector<Capsule> c0 = model.Capsules(Zero());
  const std::vector<Capsule> c = model.Capsules(q);
  EXPECT_TRUE(c[0].a.isApprox(c0[0].a, kTol));  // the pelvis capsule does not move
  EXPECT_TRUE(c[0].b.isApprox(c0[0].b, kTol));
  EXPECT_FALSE(c[2].a.isApprox(c0[2].a, 1e-3));  // the chest does
}

TEST(HumanModelTest, ArmTransLengthensOnlyTheDistalPart) {
  const HumanModel model;
  const HumanModelParams& p = model.params();
  const Eigen::Vector3d u = (p.p_PE - p.p_PS).normalized();
  Eigen::VectorXd q = Zero();
  At(q, HumanDof::kArmTrans) = 0.1;
  const std::vector<Eigen::Vector3d> j0 = model.JointPositions(Zero());
  const std::vector<Eigen::Vector3d> j = model.JointPositions(q);
  for (int i = 0; i <= 3; ++i)
    EXPECT_TRUE(j[i].isApprox(j0[i], kTol)) << HumanModel::JointNames()[i];
  for (int i = 4; i <= 6; ++i) {
    EXPECT_TRUE((j[i] - j0[i]).isApprox(0.1 * u, 1e-12)) << HumanModel::JointNames()[i];
  }
  const std::vector<Capsule> c0 = model.Capsules(Zero());
  const std::vector<Capsule> c = model.Capsules(q);
  const auto len = [](const Capsule& k) { return (k.b - k.a).norm(); };
  EXPECT_NEAR(len(c[5]), len(c0[5]) + 0.1, 1e-12);  // the upper arm stretches to the elbow
  EXPECT_TRUE(c[5].b.isApprox(j[4], kTol));
  EXPECT_NEAR(len(c[6]), len(c0[6]), 1e-12);  // forearm and hand keep their length
  EXPECT_NEAR(len(c[7]), len(c0[7]), 1e-12);
  for (int i : {0, 1, 2, 3, 4, 8, 9, 10}) {
    EXPECT_TRUE(c[i].a.isApprox(c0[i].a, kTol)) << HumanModel::CapsuleNames()[i];
    EXPECT_TRUE(c[i].b.isApprox(c0[i].b, kTol)) << HumanModel::CapsuleNames()[i];
  }
}

TEST(HumanModelTest, RigidUpperArmLeavesTheElbowGap) {
  HumanModelParams params;
  params.stretch_upper_arm = false;
  const HumanModel model(params);
  Eigen::VectorXd q = Zero();
  At(q, HumanDof::kArmTrans) = 0.1;
  const std::vector<Capsule> c = model.Capsules(q);
  EXPECT_NEAR((c[5].b - model.JointPositions(q)[4]).norm(), 0.1, 1e-12);
}

TEST(HumanModelTest, NinetyDegreeElbowTurnsTheForearmForward) {
  const HumanModel model;
  const HumanModelParams& p = model.params();
  Eigen::VectorXd q = Zero();
  At(q, HumanDof::kElbowZ) = M_PI / 2;
  const std::vector<Eigen::Vector3d> j = model.JointPositions(q);
  EXPECT_TRUE(j[4].isApprox(p.p_PE, kTol));
  // Rz(90 deg) maps (x, y, z) to (-y, x, z) about the elbow.
  const Eigen::Vector3d d = p.p_PW - p.p_PE;
  EXPECT_TRUE(j[5].isApprox(p.p_PE + Eigen::Vector3d(-d.y(), d.x(), d.z()), 1e-12));
  EXPECT_NEAR(j[5].x() - j[4].x(), 0.2506, 1e-3);
  EXPECT_NEAR(j[6].x() - j[4].x(), 0.2506 + p.hand_length, 1e-3);
}

TEST(HumanModelTest, LeftArmRestsAndMovesOnlyWithTheChest) {
  const HumanModel model;
  std::mt19937_64 rng(7);
  const std::vector<Capsule> c0 = model.Capsules(Zero());
  // Left arm hangs down beside the body.
  EXPECT_GT(c0[8].a.z() - c0[10].b.z(), 0.5);
  EXPECT_GT(c0[8].a.y(), 0.2);
  // Right-arm DoF do not move it.
  Eigen::VectorXd q = Zero();
  for (HumanDof d : {HumanDof::kShoulderX, HumanDof::kShoulderZ, HumanDof::kShoulderY,
                     HumanDof::kArmTrans, HumanDof::kElbowZ}) {
    At(q, d) = 0.4;
  }
  const std::vector<Capsule> c1 = model.Capsules(q);
  for (int i = 8; i <= 10; ++i) {
    EXPECT_TRUE(c1[i].a.isApprox(c0[i].a, kTol));
    EXPECT_TRUE(c1[i].b.isApprox(c0[i].b, kTol));
  }
  // Any posture keeps it rigid relative to the chest capsule.
  const Eigen::VectorXd qr = RandomPosture(rng);
  const std::vector<Capsule> c2 = model.Capsules(qr);
  for (int i = 8; i <= 10; ++i) {
    EXPECT_NEAR((c2[i].b - c2[2].a).norm(), (c0[i].b - c0[2].a).norm(), 1e-12);
    EXPECT_NEAR((c2[i].a - c2[2].b).norm(), (c0[i].a - c0[2].b).norm(), 1e-12);
  }
}

TEST(HumanModelTest, CapsulesFollowTheJoints) {
  const HumanModel model;
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::VectorXd q = RandomPosture(rng);
    const std::vector<Eigen::Vector3d> j = model.JointPositions(q);
    const std::vector<Capsule> c = model.Capsules(q);
    ASSERT_EQ(c.size(), HumanModel::CapsuleNames().size());
    EXPECT_TRUE(c[5].a.isApprox(j[3], 1e-12));  // upper arm: shoulder -> elbow
    EXPECT_TRUE(c[5].b.isApprox(j[4], 1e-12));
    EXPECT_TRUE(c[6].a.isApprox(j[4], 1e-12));  // forearm: elbow -> wrist
    EXPECT_TRUE(c[6].b.isApprox(j[5], 1e-12));
    EXPECT_TRUE(c[7].a.isApprox(j[5], 1e-12));  // hand: its far surface reaches the hand tip
    EXPECT_NEAR((j[6] - c[7].b).norm(), c[7].radius, 1e-12);
    EXPECT_TRUE(model.HandPosition(q).isApprox(j[6], kTol));
    EXPECT_TRUE(c[4].a.isApprox(c[4].b, kTol));  // the head is a sphere
    for (const Capsule& k : c) EXPECT_GT(k.radius, 0.04);
  }
}

TEST(HumanModelTest, RealRestPostureHangsTheArmAndFinalPosturesReachTheTable) {
  const std::string dir = std::string(FORESIGHT_DATA_DIR) + "/iros8/";
  Eigen::VectorXd q;
  if (!ReadCompoundRow(dir + "compound_0.csv", 0, &q)) {
    GTEST_SKIP() << "real data not found under " << dir;
  }
  const HumanModel model;
  std::vector<Eigen::Vector3d> j = model.JointPositions(q);
  // rShoulderX ~1.33: the upper arm hangs (mostly vertical), the hand below the pelvis.
  const Eigen::Vector3d arm = (j[4] - j[3]).normalized();
  EXPECT_LT(arm.z(), -0.9) << arm.transpose();
  EXPECT_LT(j[6].z(), j[5].z());
  EXPECT_LT(j[6].z(), j[0].z() - 0.25);
  // The last posture of every class (row 100): hand ahead of the pelvis (along its start
  // heading) at the table: fingertip z 0.5-0.65 m in the recording frame (the authors add
  // 0.15 m to reach their scene, whose table top is at 0.72 m).
  for (int k = 0; k < 8; ++k) {
    Eigen::VectorXd q0;
    Eigen::VectorXd q1;
    ASSERT_TRUE(ReadCompoundRow(dir + "compound_" + std::to_string(k) + ".csv", 0, &q0));
    ASSERT_TRUE(ReadCompoundRow(dir + "compound_" + std::to_string(k) + ".csv", 99, &q1));
    const Eigen::Vector3d hand = model.HandPosition(q1);
    const double yaw = q0(static_cast<int>(HumanDof::kPelvisRotZ));
    const Eigen::Vector2d ahead(std::cos(yaw), std::sin(yaw));
    const double forward = (hand.head<2>() - q0.head<2>()).dot(ahead);
    EXPECT_GT(forward, 0.35) << "class " << k;
    EXPECT_GT(hand.z(), 0.50) << "class " << k;
    EXPECT_LT(hand.z(), 0.65) << "class " << k;
    EXPECT_GT(model.JointPositions(q1)[5].z(), hand.z()) << "class " << k;  // wrist above
  }
}

TEST(HumanModelTest, SurfacePointsLieOnTheirCapsules) {
  const HumanModel model;
  std::mt19937_64 rng(3);
  for (double step : {0.02, 0.05}) {
    const std::vector<int> counts = model.SurfacePointsPerCapsule(step);
    ASSERT_EQ(counts.size(), HumanModel::CapsuleNames().size());
    for (int trial = 0; trial < 10; ++trial) {
      const Eigen::VectorXd q = trial == 0 ? Zero() : RandomPosture(rng);
      const Eigen::Matrix3Xd points = model.SurfacePoints(q, step);
      const std::vector<Capsule> caps = model.Capsules(q);
      int col = 0;
      for (std::size_t c = 0; c < caps.size(); ++c) {
        for (int i = 0; i < counts[c]; ++i, ++col) {
          const double d = SegmentDistance(points.col(col), caps[c].a, caps[c].b);
          ASSERT_NEAR(d, caps[c].radius, 1e-9) << HumanModel::CapsuleNames()[c] << " point " << i;
        }
      }
      EXPECT_EQ(col, points.cols());
    }
  }
}

TEST(HumanModelTest, SurfacePointCountDoesNotDependOnTheConfiguration) {
  const HumanModel model;
  std::mt19937_64 rng(5);
  for (double step : {0.01, 0.02, 0.05, 0.1}) {
    const int n = model.SurfacePointCount(step);
    EXPECT_EQ(model.SurfacePoints(Zero(), step).cols(), n);
    for (int trial = 0; trial < 10; ++trial) {
      Eigen::VectorXd q = RandomPosture(rng);
      if (trial == 1) At(q, HumanDof::kArmTrans) = 0.07;
      if (trial == 2) At(q, HumanDof::kArmTrans) = 0.13;
      EXPECT_EQ(model.SurfacePoints(q, step).cols(), n) << "step " << step;
    }
  }
  EXPECT_GT(model.SurfacePointCount(0.01), 3 * model.SurfacePointCount(0.02));
}

TEST(HumanModelTest, SurfacePointsAreSpacedAboutTheStep) {
  const HumanModel model;
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> n(0.0, 1.0);
  for (double step : {0.02, 0.05}) {
    Eigen::VectorXd q = RandomPosture(rng);
    At(q, HumanDof::kArmTrans) = 0.13;  // the most stretched upper arm in the data
    const Eigen::Matrix3Xd points = model.SurfacePoints(q, step);
    const std::vector<int> counts = model.SurfacePointsPerCapsule(step);
    const std::vector<Capsule> caps = model.Capsules(q);
    int first = 0;
    double area = 0.0;
    for (std::size_t c = 0; c < caps.size(); ++c) {
      const Capsule& k = caps[c];
      const double len = (k.b - k.a).norm();
      area += 4.0 * M_PI * k.radius * k.radius + 2.0 * M_PI * k.radius * len;
      const Eigen::Matrix3Xd mine = points.middleCols(first, counts[c]);
      first += counts[c];
      // Nearest neighbour within the capsule: not clumped, not sparse.
      double min_nn = 1e9;
      double max_nn = 0.0;
      for (int i = 0; i < mine.cols(); ++i) {
        double best = 1e9;
        for (int j = 0; j < mine.cols(); ++j) {
          if (j != i) best = std::min(best, (mine.col(i) - mine.col(j)).norm());
        }
        min_nn = std::min(min_nn, best);
        max_nn = std::max(max_nn, best);
      }
      EXPECT_GT(min_nn, 0.3 * step) << HumanModel::CapsuleNames()[c];
      EXPECT_LE(max_nn, step * (1 + 1e-9)) << HumanModel::CapsuleNames()[c];
      // Coverage: random points of the capsule surface have a sample within the step.
      for (int trial = 0; trial < 200; ++trial) {
        Eigen::Vector3d dir(n(rng), n(rng), n(rng));
        dir.normalize();
        const Eigen::Vector3d axis_point = k.a + u(rng) * (k.b - k.a);
        Eigen::Vector3d p;
        if (len > 0.0 && trial % 2 == 0) {  // on the cylinder
          const Eigen::Vector3d axis = (k.b - k.a) / len;
          const Eigen::Vector3d radial = (dir - dir.dot(axis) * axis).normalized();
          p = axis_point + k.radius * radial;
        } else {  // on a cap
          p = (trial % 4 == 1 ? k.a : k.b) + k.radius * dir;
          if (SegmentDistance(p, k.a, k.b) < k.radius - 1e-9) continue;
        }
        const double nearest = (mine.colwise() - p).colwise().norm().minCoeff();
        EXPECT_LT(nearest, step) << HumanModel::CapsuleNames()[c];
      }
    }
    // About one point per step^2 of surface.
    const double per_area = points.cols() * step * step / area;
    EXPECT_GT(per_area, 0.8) << "step " << step;
    EXPECT_LT(per_area, 2.0) << "step " << step;
  }
}

TEST(HumanModelTest, BadConfigurationsAndStepsThrow) {
  const HumanModel model;
  const Eigen::VectorXd short_q = Eigen::VectorXd::Zero(11);
  const Eigen::VectorXd long_q = Eigen::VectorXd::Zero(13);
  Eigen::VectorXd nan_q = Zero();
  nan_q(4) = std::numeric_limits<double>::quiet_NaN();
  Eigen::VectorXd inf_q = Zero();
  inf_q(0) = std::numeric_limits<double>::infinity();
  for (const Eigen::VectorXd& q : {short_q, long_q, nan_q, inf_q}) {
    EXPECT_THROW((void)model.JointPositions(q), std::invalid_argument);
    EXPECT_THROW((void)model.HandPosition(q), std::invalid_argument);
    EXPECT_THROW((void)model.Capsules(q), std::invalid_argument);
    EXPECT_THROW((void)model.SurfacePoints(q, 0.02), std::invalid_argument);
  }
  for (double step : {0.0, -0.02, 0.001, std::numeric_limits<double>::quiet_NaN(),
                      std::numeric_limits<double>::infinity()}) {
    EXPECT_THROW((void)model.SurfacePoints(Zero(), step), std::invalid_argument) << step;
  }
  try {
    (void)model.HandPosition(nan_q);
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("TorsoX"), std::string::npos) << e.what();
  }
  HumanModelParams bad;
  bad.forearm_radius = -0.01;
  EXPECT_THROW(HumanModel{bad}, std::invalid_argument);
  bad = HumanModelParams{};
  bad.p_PE = bad.p_PS;
  EXPECT_THROW(HumanModel{bad}, std::invalid_argument);
  bad = HumanModelParams{};
  bad.hand_length = 0.03;  // shorter than the hand radius
  EXPECT_THROW(HumanModel{bad}, std::invalid_argument);
}

TEST(HumanModelTest, CopiesAndThreadsGiveTheSameSurfacePoints) {
  const HumanModel model;
  std::mt19937_64 rng(13);
  const Eigen::VectorXd q = RandomPosture(rng);
  const Eigen::Matrix3Xd expected02 = model.SurfacePoints(q, 0.02);
  const HumanModel copy = model;
  EXPECT_TRUE(copy.SurfacePoints(q, 0.02).isApprox(expected02, 0.0));
  const Eigen::Matrix3Xd expected03 = HumanModel().SurfacePoints(q, 0.03);
  std::vector<Eigen::Matrix3Xd> results(8);
  std::vector<std::thread> threads;
  threads.reserve(8);
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&, t] { results[t] = copy.SurfacePoints(q, t % 2 ? 0.03 : 0.02); });
  }
  for (std::thread& t : threads) t.join();
  for (int t = 0; t < 8; ++t) {
    EXPECT_EQ(results[t], t % 2 ? expected03 : expected02) << "thread " << t;
  }
}

std::vector<BodyPoint> AllLandmarks(const HumanModel& model) {
  std::vector<BodyPoint> points;
  for (const std::string& name : HumanModel::LandmarkNames())
    points.push_back(model.Landmark(name));
  return points;
}

TEST(HumanModelTest, LandmarksFollowTheJointPositions) {
  const HumanModel model;
  std::mt19937_64 rng(3);
  const std::vector<BodyPoint> points = AllLandmarks(model);
  Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(points.size()));
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::VectorXd q = RandomPosture(rng);
    model.PointPositions(q, 1.0, points, p);
    const std::vector<Eigen::Vector3d> joints = model.JointPositions(q);
    // JointNames(): pelvis, lumbar, neck, right_shoulder, right_elbow, right_wrist, right_hand.
    for (std::size_t j = 0; j < joints.size(); ++j) {
      const int landmark = HumanModel::LandmarkIndex(HumanModel::JointNames()[j]);
      ASSERT_GE(landmark, 0) << HumanModel::JointNames()[j];
      EXPECT_TRUE(p.col(landmark).isApprox(joints[j], 1e-12)) << HumanModel::JointNames()[j];
    }
    // The hips sit on the pelvis, mirrored; the palm between the wrist and the hand tip.
    const auto at = [&](const char* name) {
      return Eigen::Vector3d(p.col(HumanModel::LandmarkIndex(name)));
    };
    EXPECT_NEAR((at("right_hip") - at("pelvis")).norm(), (at("left_hip") - at("pelvis")).norm(),
                1e-12);
    EXPECT_TRUE(at("mid_hip").isApprox(0.5 * (at("right_hip") + at("left_hip")), 1e-12));
    EXPECT_TRUE(
        at("neck_base").isApprox(0.5 * (at("right_shoulder") + at("left_shoulder")), 1e-12));
    const Eigen::Vector3d forearm = (at("right_wrist") - at("right_elbow")).normalized();
    EXPECT_TRUE(
        at("right_palm").isApprox(at("right_wrist") + model.params().palm_length * forearm, 1e-12));
  }
}

TEST(HumanModelTest, BodyScaleMultipliesEveryLengthAboutThePelvis) {
  const HumanModel model;
  std::mt19937_64 rng(5);
  const std::vector<BodyPoint> points = AllLandmarks(model);
  const Eigen::Index n = static_cast<Eigen::Index>(points.size());
  Eigen::Matrix3Xd unit(3, n);
  Eigen::Matrix3Xd scaled(3, n);
  for (int trial = 0; trial < 10; ++trial) {
    const Eigen::VectorXd q = RandomPosture(rng);
    model.PointPositions(q, 1.0, points, unit);
    model.PointPositions(q, 1.15, points, scaled);
    const Eigen::Vector3d t = q.head<3>();
    for (Eigen::Index i = 0; i < n; ++i) {
      EXPECT_TRUE((scaled.col(i) - t).isApprox(1.15 * (unit.col(i) - t), 1e-12));
    }
  }
}

TEST(HumanModelTest, PointJacobianMatchesFiniteDifferences) {
  const HumanModel model;
  std::mt19937_64 rng(7);
  const std::vector<BodyPoint> points = AllLandmarks(model);
  const Eigen::Index n = static_cast<Eigen::Index>(points.size());
  Eigen::Matrix3Xd p(3, n);
  Eigen::MatrixXd J(3 * n, kHumanDof);
  Eigen::Matrix3Xd plus(3, n);
  Eigen::Matrix3Xd minus(3, n);
  for (const double scale : {1.0, 0.87}) {
    for (int trial = 0; trial < 10; ++trial) {
      const Eigen::VectorXd q = RandomPosture(rng);
      model.PointJacobian(q, scale, points, p, J);
      Eigen::Matrix3Xd direct(3, n);
      model.PointPositions(q, scale, points, direct);
      EXPECT_TRUE(p.isApprox(direct, 1e-14));
      const double h = 1e-6;
      for (int d = 0; d < kHumanDof; ++d) {
        Eigen::VectorXd qp = q;
        Eigen::VectorXd qm = q;
        qp(d) += h;
        qm(d) -= h;
        model.PointPositions(qp, scale, points, plus);
        model.PointPositions(qm, scale, points, minus);
        const Eigen::Matrix3Xd numeric = (plus - minus) / (2 * h);
        for (Eigen::Index i = 0; i < n; ++i) {
          EXPECT_LT((J.block<3, 1>(3 * i, d) - numeric.col(i)).norm(), 1e-7)
              << HumanModel::LandmarkNames()[static_cast<std::size_t>(i)] << " d/d "
              << HumanDofNames()[d] << " scale " << scale;
        }
      }
    }
  }
}

TEST(HumanModelTest, UnknownLandmarksAndBadScalesOrShapesThrow) {
  const HumanModel model;
  EXPECT_EQ(HumanModel::LandmarkIndex("left_elbow"), -1);
  try {
    (void)model.Landmark("left_elbow");
    ADD_FAILURE() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("left_elbow"));
    EXPECT_THAT(e.what(), ::testing::HasSubstr("right_elbow"));  // the known names are listed
  }
  const std::vector<BodyPoint> points = {model.Landmark("right_wrist")};
  Eigen::Matrix3Xd p(3, 1);
  for (const double bad : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(),
                           std::numeric_limits<double>::infinity()}) {
    EXPECT_THROW(model.PointPositions(Zero(), bad, points, p), std::invalid_argument);
  }
  Eigen::Matrix3Xd wrong(3, 2);
  EXPECT_THROW(model.PointPositions(Zero(), 1.0, points, wrong), std::invalid_argument);
  Eigen::MatrixXd J(3, kHumanDof - 1);
  EXPECT_THROW(model.PointJacobian(Zero(), 1.0, points, p, J), std::invalid_argument);
  HumanModelParams bad;
  bad.palm_length = bad.hand_length;
  EXPECT_THROW(HumanModel{bad}, std::invalid_argument);
}

}  // namespace
}  // namespace foresight::motion
