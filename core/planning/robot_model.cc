#include "core/planning/robot_model.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "core/common/demand.h"

namespace foresight::planning {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();

// URDF mounting of the right arm (pr2.urdf.xacro, torso and shoulder xacros).
constexpr double kBaseToTorsoX = -0.05;
constexpr double kBaseToTorsoZ = 0.051 + 0.739675;  // base_footprint -> base_link -> torso_lift
constexpr double kTorsoToPanY = -0.188;
constexpr double kPanToLiftX = 0.1;
constexpr double kUpperArmLength = 0.4;   // upper-arm roll -> elbow flex
constexpr double kForearmLength = 0.321;  // forearm roll -> wrist flex
constexpr double kPalmToTool = 0.18;      // palm -> r_gripper_tool_frame
constexpr double kTorsoMax = 0.33;
constexpr double kFingerMax = 0.548;

// Rotation axis of each joint in its own frame: 0 = x, 1 = y, 2 = z.
constexpr std::array<int, kArmDof> kJointAxis = {2, 1, 0, 1, 0, 1, 0};

const std::array<const char*, kArmDof> kJointNames = {
    "r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint", "r_elbow_flex_joint",
    "r_forearm_roll_joint", "r_wrist_flex_joint",    "r_wrist_roll_joint"};

const std::array<const char*, kNumArmFrames> kFrameNames = {
    "torso_lift_link",       "r_shoulder_pan_link", "r_shoulder_lift_link",
    "r_upper_arm_roll_link", "r_elbow_flex_link",   "r_forearm_roll_link",
    "r_wrist_flex_link",     "r_wrist_roll_link",   "r_gripper_tool_frame"};

// Distance along the chain from the shoulder-pan origin to each frame origin, m (the offsets are
// all along x or y, so this bounds the distance for every configuration).
constexpr std::array<double, kNumArmFrames> kChainDistance = {
    0.188,
    0.0,
    kPanToLiftX,
    kPanToLiftX,
    kPanToLiftX + kUpperArmLength,
    kPanToLiftX + kUpperArmLength,
    kPanToLiftX + kUpperArmLength + kForearmLength,
    kPanToLiftX + kUpperArmLength + kForearmLength,
    kPanToLiftX + kUpperArmLength + kForearmLength + kPalmToTool};

// Largest |x| the fast reduction below handles; beyond (and NaN) std::sin/cos are used.
constexpr double kFastSinCosLimit = 1e5;

// sin and cos of x for |x| < kFastSinCosLimit, accurate to about 1 ulp: reduction by multiples
// of pi/2 in three parts (Cody-Waite), then Taylor series on [-pi/4, pi/4], whose truncation
// error (< 5e-17) is below double rounding. About 4x cheaper than libm's sincos, which dominated
// forward kinematics. Only double arithmetic, compares and selects (the rounding by the 1.5 * 2^52
// trick, the quadrant selected arithmetically), so a loop over it vectorises even on SSE2.
inline void SinCosReduced(double x, double* s, double* c) {
  constexpr double kTwoOverPi = 0.63661977236758134308;
  // pi/2 = a + b + c with 30-bit a and b, so k * a and k * b are exact for |k| < 2^23.
  constexpr double kPio2a = 1.570796325802803;
  constexpr double kPio2b = 9.920935791635221e-10;
  constexpr double kPio2c = 5.170182981794105e-19;
  // Adding and subtracting 1.5 * 2^52 rounds |v| < 2^51 to the nearest integer (ties to even).
  constexpr double kRound = 6755399441055744.0;
  const double k = (x * kTwoOverPi + kRound) - kRound;
  const double r = ((x - k * kPio2a) - k * kPio2b) - k * kPio2c;
  const double r2 = r * r;
  // sin r = r - r^3/3! + ... + r^15/15!;  cos r = 1 - r^2/2! + ... + r^16/16!.
  const double sin_r =
      r + r * r2 *
              (-1.0 / 6 +
               r2 * (1.0 / 120 +
                     r2 * (-1.0 / 5040 +
                           r2 * (1.0 / 362880 +
                                 r2 * (-1.0 / 39916800 +
                                       r2 * (1.0 / 6227020800 + r2 * (-1.0 / 1307674368000.0)))))));
  const double cos_r =
      1.0 +
      r2 * (-0.5 +
            r2 * (1.0 / 24 +
                  r2 * (-1.0 / 720 +
                        r2 * (1.0 / 40320 + r2 * (-1.0 / 3628800 +
                                                  r2 * (1.0 / 479001600 +
                                                        r2 * (-1.0 / 87178291200.0 +
                                                              r2 * (1.0 / 20922789888000.0))))))));
  // q = k - 4 round(k / 4) in {-2, ..., 2} is k mod 4 up to a multiple of 4; by quadrant
  // (k mod 4 = 0, 1, 2, 3): (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s).
  const double q = k - 4.0 * ((0.25 * k + kRound) - kRound);
  const bool odd = std::abs(q) == 1.0;
  const double a = odd ? cos_r : sin_r;
  const double b = odd ? sin_r : cos_r;
  *s = ((q < -0.5) | (q > 1.5)) ? -a : a;  // q = -1, 2, -2
  *c = ((q > 0.5) | (q < -1.5)) ? -b : b;  // q = 1, 2, -2
}

inline void SinCosScalar(double x, double* s, double* c) {
  if (!(std::abs(x) < kFastSinCosLimit)) {
    *s = std::sin(x);
    *c = std::cos(x);
    return;
  }
  SinCosReduced(x, s, c);
}

// out = R * Rot(Axis, angle) for an elementary rotation given by s = sin(angle), c = cos(angle):
// the two columns the rotation mixes, the third copied.
template <int Axis>
inline void RotateLocal(const Eigen::Matrix3d& R, double s, double c, Eigen::Matrix3d& out) {
  constexpr int a = Axis == 0 ? 1 : 0;  // out.col(a) = c * R.col(a) +- s * R.col(b)
  constexpr int b = Axis == 2 ? 1 : 2;
  for (int i = 0; i < 3; ++i) {
    const double ra = R(i, a);
    const double rb = R(i, b);
    out(i, a) = Axis == 1 ? c * ra - s * rb : c * ra + s * rb;
    out(i, b) = Axis == 1 ? s * ra + c * rb : -s * ra + c * rb;
    out(i, Axis) = R(i, Axis);
  }
}

}  // namespace

RobotModel::RobotModel(const RobotPlacement& placement, const RobotModelParams& params)
    : placement_(placement), params_(params) {
  if (!std::isfinite(placement.x) || !std::isfinite(placement.y) || !std::isfinite(placement.yaw) ||
      !std::isfinite(placement.torso)) {
    std::ostringstream msg;
    msg << "RobotModel: placement must be finite, got x=" << placement.x << " y=" << placement.y
        << " yaw=" << placement.yaw << " torso=" << placement.torso;
    throw std::invalid_argument(msg.str());
  }
  if (placement.torso < 0.0 || placement.torso > kTorsoMax) {
    std::ostringstream msg;
    msg << "RobotModel: torso " << placement.torso << " m outside [0, " << kTorsoMax << "]";
    throw std::invalid_argument(msg.str());
  }
  if (!(params.finger_angle >= 0.0 && params.finger_angle <= kFingerMax)) {
    std::ostringstream msg;
    msg << "RobotModel: finger_angle " << params.finger_angle << " rad outside [0, " << kFingerMax
        << "]";
    throw std::invalid_argument(msg.str());
  }
  if (!(params.point_spacing > 0.0 && std::isfinite(params.point_spacing))) {
    std::ostringstream msg;
    msg << "RobotModel: point_spacing must be positive and finite, got " << params.point_spacing;
    throw std::invalid_argument(msg.str());
  }

  X_WB_ = Eigen::Isometry3d::Identity();
  X_WB_.linear() = Eigen::AngleAxisd(placement.yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  X_WB_.translation() = Eigen::Vector3d(placement.x, placement.y, 0.0);
  R_WT_ = X_WB_.linear();
  p_WT_ = X_WB_ * Eigen::Vector3d(kBaseToTorsoX, 0.0, kBaseToTorsoZ + placement.torso);

  lower_.resize(kArmDof);
  upper_.resize(kArmDof);
  velocity_.resize(kArmDof);
  lower_ << -kPi / 4 - 1.5, -0.5236, -1.55 - 2.35, -2.3213, -kInf, -2.18, -kInf;
  upper_ << -kPi / 4 + 1.5, 1.3963, -1.55 + 2.35, 0.0, kInf, 0.0, kInf;
  velocity_ << 0.6 * 3.48, 0.6 * 3.47, 0.6 * 5.45, 0.6 * 5.5, 0.6 * 6.0, 0.6 * 5.13, 0.6 * 6.0;

  // SBPL PR2 right-arm sphere model (reference/models.md 1.5a), in URDF link frames.
  // The shoulder-pan sphere only turns about the vertical pan axis above the robot's own base
  // footprint: it can meet nothing but the robot's torso, which it always touches, so it is
  // kept for the interference cost and excluded from the static-obstacle test.
  AddSphere("sh0", ArmFrame::kShoulderPan, 0.13, 0.0, -0.04, 0.16, /*check_static=*/false);
  // Upper-arm coverage from the shoulder-lift axis to the first SBPL sphere (the upper-arm
  // collision mesh starts at x = 0.042 with radius 0.098, models.md 1.4).
  AddSphere("ua_root", ArmFrame::kUpperArmRoll, 0.08, 0.0, 0.0, 0.09);
  AddSphere("ua0", ArmFrame::kUpperArmRoll, 0.18, 0.0, -0.015, 0.11);
  AddSphere("ua1", ArmFrame::kUpperArmRoll, 0.26, 0.0, -0.035, 0.08);
  AddSphere("ua2", ArmFrame::kUpperArmRoll, 0.3275, 0.0, -0.035, 0.08);
  AddSphere("ua3", ArmFrame::kUpperArmRoll, 0.40, 0.0, 0.0, 0.105);
  // Forearm coverage between the elbow and the first SBPL forearm sphere.
  AddSphere("fa_root", ArmFrame::kForearmRoll, 0.05, 0.0, 0.0, 0.08);
  AddSphere("fa0", ArmFrame::kForearmRoll, 0.13, 0.0, 0.005, 0.075);
  AddSphere("fa1", ArmFrame::kForearmRoll, 0.20, 0.025, -0.01, 0.055);
  AddSphere("fa2", ArmFrame::kForearmRoll, 0.20, -0.025, -0.01, 0.055);
  AddSphere("fa3", ArmFrame::kForearmRoll, 0.265, 0.0275, -0.015, 0.05);
  AddSphere("fa4", ArmFrame::kForearmRoll, 0.265, -0.0275, -0.015, 0.05);
  AddSphere("fa5", ArmFrame::kForearmRoll, 0.32, 0.0225, -0.005, 0.05);
  AddSphere("fa6", ArmFrame::kForearmRoll, 0.32, -0.0225, -0.005, 0.05);
  AddSphere("gr0", ArmFrame::kWristRoll, 0.0725, -0.0175, 0.0, 0.04);
  AddSphere("gr1", ArmFrame::kWristRoll, 0.0725, 0.0175, 0.0, 0.04);
  AddSphere("gr2", ArmFrame::kWristRoll, 0.0925, 0.0, 0.0, 0.04);

  // Fingers and tips: the finger joints are held at params.finger_angle, so their spheres are
  // rigid in the palm (= wrist roll) frame. Finger joint at (0.07691, +-0.01, 0) about +-z; the
  // tip joints at (0.09137, +-0.00495, 0) turn back by the same angle (mimic joints).
  for (int side = 0; side < 2; ++side) {
    const double sign = side == 0 ? 1.0 : -1.0;  // left finger, right finger
    const double a = sign * params.finger_angle;
    Eigen::Isometry3d X_PF = Eigen::Isometry3d::Identity();
    X_PF.translation() = Eigen::Vector3d(0.07691, sign * 0.01, 0.0);
    X_PF.linear() = Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    Eigen::Isometry3d X_FT = Eigen::Isometry3d::Identity();
    X_FT.translation() = Eigen::Vector3d(0.09137, sign * 0.00495, 0.0);
    X_FT.linear() = Eigen::AngleAxisd(-a, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    const Eigen::Isometry3d X_PT = X_PF * X_FT;
    const Eigen::Vector3d f0 = X_PF * Eigen::Vector3d(0.03, sign * 0.025, 0.0);
    const Eigen::Vector3d f1 = X_PF * Eigen::Vector3d(0.08, sign * 0.0175, 0.0);
    const Eigen::Vector3d t0 = X_PT * Eigen::Vector3d(0.015, sign * 0.005, 0.0);
    const Eigen::Vector3d t1 = X_PT * Eigen::Vector3d(0.035, sign * 0.005, 0.0);
    AddSphere(side == 0 ? "lf0" : "rf0", ArmFrame::kWristRoll, f0.x(), f0.y(), f0.z(), 0.04);
    AddSphere(side == 0 ? "lf1" : "rf1", ArmFrame::kWristRoll, f1.x(), f1.y(), f1.z(), 0.035);
    AddSphere(side == 0 ? "lt0" : "rt0", ArmFrame::kWristRoll, t0.x(), t0.y(), t0.z(), 0.03);
    AddSphere(side == 0 ? "lt1" : "rt1", ArmFrame::kWristRoll, t1.x(), t1.y(), t1.z(), 0.02);
  }

  // Interference points (paper V-A): every sphere centre plus points along the link axes of the
  // upper arm, the forearm and the gripper, every point_spacing.
  for (const CollisionSphere& s : spheres_) points_.push_back(BodyPoint{s.frame, s.p_FC});
  const auto add_axis = [this](ArmFrame frame, double length, bool include_end) {
    const int count = static_cast<int>(std::floor(length / params_.point_spacing + 1e-9));
    for (int i = 0; i <= count; ++i) {
      const double x = std::min(i * params_.point_spacing, length);
      if (!include_end && x >= length - 1e-12) break;
      points_.push_back(BodyPoint{static_cast<int>(frame), Eigen::Vector3d(x, 0.0, 0.0)});
    }
    if (include_end && count * params_.point_spacing < length - 1e-12) {
      points_.push_back(BodyPoint{static_cast<int>(frame), Eigen::Vector3d(length, 0.0, 0.0)});
    }
  };
  add_axis(ArmFrame::kUpperArmRoll, kUpperArmLength, false);
  add_axis(ArmFrame::kForearmRoll, kForearmLength, false);
  add_axis(ArmFrame::kWristRoll, kPalmToTool, true);

  Finalise();
}

void RobotModel::AddSphere(const char* name, ArmFrame frame, double x, double y, double z, double r,
                           bool check_static) {
  CollisionSphere s;
  s.name = name;
  s.frame = static_cast<int>(frame);
  s.p_FC = Eigen::Vector3d(x, y, z);
  s.radius = r;
  s.check_static = check_static;
  spheres_.push_back(std::move(s));
}

void RobotModel::Finalise() {
  std::stable_sort(
      spheres_.begin(), spheres_.end(),
      [](const CollisionSphere& a, const CollisionSphere& b) { return a.frame < b.frame; });
  std::stable_sort(points_.begin(), points_.end(),
                   [](const BodyPoint& a, const BodyPoint& b) { return a.frame < b.frame; });
  for (int f = 0; f < kNumArmFrames; ++f) {
    int b = 0;
    while (b < static_cast<int>(spheres_.size()) && spheres_[b].frame < f) ++b;
    int e = b;
    while (e < static_cast<int>(spheres_.size()) && spheres_[e].frame == f) ++e;
    sphere_range_[f] = {b, e};
    b = 0;
    while (b < static_cast<int>(points_.size()) && points_[b].frame < f) ++b;
    e = b;
    while (e < static_cast<int>(points_.size()) && points_[e].frame == f) ++e;
    point_range_[f] = {b, e};
  }
}

const std::array<const char*, kArmDof>& RobotModel::joint_names() { return kJointNames; }

const char* RobotModel::frame_name(int frame) {
  FORESIGHT_DEMAND(frame >= 0 && frame < kNumArmFrames);
  return kFrameNames[frame];
}

bool RobotModel::WithinLimits(const Eigen::Ref<const Eigen::VectorXd>& q, double tolerance) const {
  if (q.size() != kArmDof) return false;
  for (int j = 0; j < kArmDof; ++j) {
    if (!std::isfinite(q[j])) return false;
    if (q[j] < lower_[j] - tolerance || q[j] > upper_[j] + tolerance) return false;
  }
  return true;
}

std::string RobotModel::DescribeLimitViolation(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  std::ostringstream msg;
  if (q.size() != kArmDof) {
    msg << "expected " << kArmDof << " joint values, got " << q.size();
    return msg.str();
  }
  for (int j = 0; j < kArmDof; ++j) {
    if (!std::isfinite(q[j])) {
      msg << kJointNames[j] << " (joint " << j << ") is not finite (" << q[j] << ")";
      return msg.str();
    }
    if (q[j] < lower_[j] || q[j] > upper_[j]) {
      msg << kJointNames[j] << " (joint " << j << ") = " << q[j] << " rad outside [" << lower_[j]
          << ", " << upper_[j] << "]";
      return msg.str();
    }
  }
  return {};
}

Eigen::VectorXd RobotModel::WrapContinuous(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  FORESIGHT_DEMAND(q.size() == kArmDof);
  Eigen::VectorXd out = q;
  for (int j = 0; j < kArmDof; ++j) {
    if (!is_continuous(j)) continue;
    double a = std::remainder(out[j], 2.0 * kPi);  // [-pi, pi]
    if (a <= -kPi) a += 2.0 * kPi;
    out[j] = a;
  }
  return out;
}

Eigen::VectorXd RobotModel::UnwrapNear(const Eigen::Ref<const Eigen::VectorXd>& q,
                                       const Eigen::Ref<const Eigen::VectorXd>& reference) const {
  FORESIGHT_DEMAND(q.size() == kArmDof && reference.size() == kArmDof);
  Eigen::VectorXd out = q;
  for (int j = 0; j < kArmDof; ++j) {
    if (!is_continuous(j)) continue;
    out[j] = reference[j] + std::remainder(q[j] - reference[j], 2.0 * kPi);
  }
  return out;
}

void RobotModel::SinCos(const double* __restrict x, double* __restrict s, double* __restrict c,
                        int n) {
  // The angle (0 on the slow path) goes through s: a select feeding the reduction directly
  // keeps GCC 12 from vectorising, two simple loops vectorise.
  for (int i = 0; i < n; ++i) s[i] = std::abs(x[i]) < kFastSinCosLimit ? x[i] : 0.0;
  for (int i = 0; i < n; ++i) SinCosReduced(s[i], &s[i], &c[i]);
  // The rare slow path (huge, infinite or NaN angles) in a second pass.
  for (int i = 0; i < n; ++i) {
    if (std::abs(x[i]) < kFastSinCosLimit) continue;
    s[i] = std::sin(x[i]);
    c[i] = std::cos(x[i]);
  }
}

void RobotModel::ForwardKinematics(const Eigen::Ref<const Eigen::VectorXd>& q,
                                   FkWorkspace& ws) const {
  FORESIGHT_DEMAND(q.size() == kArmDof);
  std::array<double, kArmDof> s;
  std::array<double, kArmDof> c;
  for (int j = 0; j < kArmDof; ++j) SinCosScalar(q[j], &s[j], &c[j]);
  ForwardKinematicsFromSinCos(s.data(), c.data(), ws);
}

void RobotModel::ForwardKinematicsFromSinCos(const double* s, const double* c,
                                             FkWorkspace& ws) const {
  // The chain unrolled (joint axes z, y, x, y, x, y, x; see kJointAxis). Joint origin offsets,
  // in the parent frame: only the pan (along y) and the lift, elbow and wrist flex (along x)
  // move the origin.
  static_assert(kJointAxis[0] == 2 && kJointAxis[1] == 1 && kJointAxis[2] == 0 &&
                kJointAxis[3] == 1 && kJointAxis[4] == 0 && kJointAxis[5] == 1 &&
                kJointAxis[6] == 0);
  std::array<Eigen::Matrix3d, kNumArmFrames>& R = ws.R_WF;
  std::array<Eigen::Vector3d, kNumArmFrames>& p = ws.p_WF;
  R[0] = R_WT_;
  p[0] = p_WT_;
  p[1] = p[0] + kTorsoToPanY * R[0].col(1);
  RotateLocal<2>(R[0], s[0], c[0], R[1]);
  p[2] = p[1] + kPanToLiftX * R[1].col(0);
  RotateLocal<1>(R[1], s[1], c[1], R[2]);
  p[3] = p[2];
  RotateLocal<0>(R[2], s[2], c[2], R[3]);
  p[4] = p[3] + kUpperArmLength * R[3].col(0);
  RotateLocal<1>(R[3], s[3], c[3], R[4]);
  p[5] = p[4];
  RotateLocal<0>(R[4], s[4], c[4], R[5]);
  p[6] = p[5] + kForearmLength * R[5].col(0);
  RotateLocal<1>(R[5], s[5], c[5], R[6]);
  p[7] = p[6];
  RotateLocal<0>(R[6], s[6], c[6], R[7]);
  R[8] = R[7];
  p[8] = p[7] + kPalmToTool * R[7].col(0);
}

Eigen::Isometry3d RobotModel::FramePose(const Eigen::Ref<const Eigen::VectorXd>& q,
                                        ArmFrame frame) const {
  FkWorkspace ws;
  ForwardKinematics(q, ws);
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = ws.R_WF[static_cast<int>(frame)];
  X.translation() = ws.p_WF[static_cast<int>(frame)];
  return X;
}

Eigen::Vector3d RobotModel::JointAxisW(const FkWorkspace& ws, int joint) {
  FORESIGHT_DEMAND(joint >= 0 && joint < kArmDof);
  return ws.R_WF[joint + 1].col(kJointAxis[joint]);
}

const Eigen::Vector3d& RobotModel::JointOriginW(const FkWorkspace& ws, int joint) {
  FORESIGHT_DEMAND(joint >= 0 && joint < kArmDof);
  return ws.p_WF[joint + 1];
}

void RobotModel::SphereCentresW(const FkWorkspace& ws,
                                Eigen::Ref<Eigen::Matrix3Xd> centres_W) const {
  FORESIGHT_DEMAND(centres_W.cols() == static_cast<Eigen::Index>(spheres_.size()));
  for (size_t i = 0; i < spheres_.size(); ++i) {
    const CollisionSphere& s = spheres_[i];
    centres_W.col(static_cast<Eigen::Index>(i)) = ws.R_WF[s.frame] * s.p_FC + ws.p_WF[s.frame];
  }
}

void RobotModel::PointsW(const FkWorkspace& ws, Eigen::Ref<Eigen::Matrix3Xd> points_W) const {
  FORESIGHT_DEMAND(points_W.cols() == static_cast<Eigen::Index>(points_.size()));
  for (size_t i = 0; i < points_.size(); ++i) {
    const BodyPoint& b = points_[i];
    points_W.col(static_cast<Eigen::Index>(i)) = ws.R_WF[b.frame] * b.p_FP + ws.p_WF[b.frame];
  }
}

Eigen::AlignedBox3d RobotModel::ReachBoxW() const {
  const Eigen::Vector3d p_WS = p_WT_ + kTorsoToPanY * R_WT_.col(1);  // shoulder-pan origin
  double reach = 0.0;
  for (const CollisionSphere& s : spheres_) {
    reach = std::max(reach, kChainDistance[s.frame] + s.p_FC.norm() + s.radius);
  }
  const Eigen::Vector3d half = Eigen::Vector3d::Constant(reach);
  return Eigen::AlignedBox3d(p_WS - half, p_WS + half);
}

}  // namespace foresight::planning
