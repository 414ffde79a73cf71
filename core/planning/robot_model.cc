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

// out = R * Rot(axis, angle) for a general unit axis (Rodrigues).
inline void RotateGeneral(const Eigen::Matrix3d& R, const Eigen::Vector3d& u, double s, double c,
                          Eigen::Matrix3d& out) {
  const double t = 1.0 - c;
  Eigen::Matrix3d rot;
  rot << c + t * u.x() * u.x(), t * u.x() * u.y() - s * u.z(), t * u.x() * u.z() + s * u.y(),
      t * u.y() * u.x() + s * u.z(), c + t * u.y() * u.y(), t * u.y() * u.z() - s * u.x(),
      t * u.z() * u.x() - s * u.y(), t * u.z() * u.y() + s * u.x(), c + t * u.z() * u.z();
  out.noalias() = R * rot;
}

bool IsRigid(const Eigen::Isometry3d& X) {
  if (!X.matrix().allFinite()) return false;
  const Eigen::Matrix3d R = X.linear();
  return (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-9 &&
         R.determinant() > 0.0;
}

}  // namespace

RobotModel::RobotModel(std::shared_ptr<const RobotDescription> description,
                       const Eigen::Isometry3d& X_WB)
    : description_(std::move(description)), X_WB_(X_WB) {
  if (!description_) throw std::invalid_argument("RobotModel: robot description is null");
  if (!IsRigid(X_WB)) {
    std::ostringstream msg;
    msg << "RobotModel: the mounting of '" << description_->name
        << "' must be a finite rigid transform, got\n"
        << X_WB.matrix();
    throw std::invalid_argument(msg.str());
  }
  const RobotDescription& d = *description_;
  dof_ = d.dof();
  FORESIGHT_DEMAND(dof_ >= 1 && dof_ <= kMaxDof && d.chain.size() == d.joints.size());
  FORESIGHT_DEMAND(d.tip_frame >= 0 && d.tip_frame <= dof_);
  lower_.resize(dof_);
  upper_.resize(dof_);
  velocity_.resize(dof_);
  acceleration_.resize(dof_);
  noise_stddev_.resize(dof_);
  frame_names_.push_back(d.base_link);
  chain_distance_.assign(static_cast<size_t>(dof_) + 1, 0.0);
  for (int j = 0; j < dof_; ++j) {
    const JointInfo& info = d.joints[static_cast<size_t>(j)];
    const ChainJoint& cj = d.chain[static_cast<size_t>(j)];
    joint_names_.push_back(info.name);
    lower_[j] = info.lower;
    upper_[j] = info.upper;
    velocity_[j] = info.velocity;
    acceleration_[j] = info.acceleration;
    noise_stddev_[j] = info.noise_stddev;
    JointStep step;
    step.R_PJ = cj.X_PJ.linear();
    step.p_PJ = cj.X_PJ.translation();
    step.rotated = !step.R_PJ.isIdentity(0.0);
    step.axis_J = cj.axis_J;
    step.prismatic = info.type == JointType::kPrismatic;
    for (int a = 0; a < 3; ++a) {
      if (std::abs(cj.axis_J[a]) == 1.0) {
        step.axis = a;
        step.sign = cj.axis_J[a];
      }
    }
    steps_.push_back(step);
    const double travel =
        step.prismatic ? std::max(std::abs(info.lower), std::abs(info.upper)) : 0.0;
    // From the first joint's (fixed) frame origin: the offset to this joint, then its travel.
    chain_distance_[static_cast<size_t>(j) + 1] =
        (j == 0 ? 0.0 : chain_distance_[static_cast<size_t>(j)] + step.p_PJ.norm()) + travel;
  }
  for (const LinkFrame& l : d.links) {
    if (l.frame >= 1 && static_cast<int>(frame_names_.size()) == l.frame) {
      frame_names_.push_back(l.name);
    }
  }
  FORESIGHT_DEMAND(static_cast<int>(frame_names_.size()) == dof_ + 1);
  sphere_range_.assign(static_cast<size_t>(dof_) + 1, {0, 0});
  point_range_.assign(static_cast<size_t>(dof_) + 1, {0, 0});
  const auto ranges = [this](auto&& items, std::vector<std::pair<int, int>>& range) {
    for (int f = 0; f <= dof_; ++f) {
      int b = 0;
      while (b < static_cast<int>(items.size()) && items[static_cast<size_t>(b)].frame < f) ++b;
      int e = b;
      while (e < static_cast<int>(items.size()) && items[static_cast<size_t>(e)].frame == f) ++e;
      range[static_cast<size_t>(f)] = {b, e};
    }
  };
  ranges(d.spheres, sphere_range_);
  ranges(d.points, point_range_);
}

const std::string& RobotModel::frame_name(int frame) const {
  FORESIGHT_DEMAND(frame >= 0 && frame <= dof_);
  return frame_names_[static_cast<size_t>(frame)];
}

bool RobotModel::WithinLimits(const Eigen::Ref<const Eigen::VectorXd>& q, double tolerance) const {
  if (q.size() != dof_) return false;
  for (int j = 0; j < dof_; ++j) {
    if (!std::isfinite(q[j])) return false;
    if (q[j] < lower_[j] - tolerance || q[j] > upper_[j] + tolerance) return false;
  }
  return true;
}

std::string RobotModel::DescribeLimitViolation(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  std::ostringstream msg;
  if (q.size() != dof_) {
    msg << "expected " << dof_ << " joint values (" << description_->name << "), got " << q.size();
    return msg.str();
  }
  for (int j = 0; j < dof_; ++j) {
    const std::string& name = joint_names_[static_cast<size_t>(j)];
    if (!std::isfinite(q[j])) {
      msg << name << " (joint " << j << ") is not finite (" << q[j] << ")";
      return msg.str();
    }
    if (q[j] < lower_[j] || q[j] > upper_[j]) {
      const bool prismatic =
          description_->joints[static_cast<size_t>(j)].type == JointType::kPrismatic;
      msg << name << " (joint " << j << ") = " << q[j] << (prismatic ? " m" : " rad")
          << " outside [" << lower_[j] << ", " << upper_[j] << "]";
      return msg.str();
    }
  }
  return {};
}

Eigen::VectorXd RobotModel::WrapContinuous(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  FORESIGHT_DEMAND(q.size() == dof_);
  Eigen::VectorXd out = q;
  for (int j = 0; j < dof_; ++j) {
    if (!is_continuous(j)) continue;
    double a = std::remainder(out[j], 2.0 * kPi);  // [-pi, pi]
    if (a <= -kPi) a += 2.0 * kPi;
    out[j] = a;
  }
  return out;
}

Eigen::VectorXd RobotModel::UnwrapNear(const Eigen::Ref<const Eigen::VectorXd>& q,
                                       const Eigen::Ref<const Eigen::VectorXd>& reference) const {
  FORESIGHT_DEMAND(q.size() == dof_ && reference.size() == dof_);
  Eigen::VectorXd out = q;
  for (int j = 0; j < dof_; ++j) {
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
  FORESIGHT_DEMAND(q.size() == dof_);
  std::array<double, kMaxDof> s;
  std::array<double, kMaxDof> c;
  for (int j = 0; j < dof_; ++j) SinCosScalar(q[j], &s[j], &c[j]);
  ForwardKinematicsFromSinCos(q.data(), s.data(), c.data(), ws);
}

void RobotModel::ForwardKinematicsFromSinCos(const double* q, const double* s, const double* c,
                                             FkWorkspace& ws) const {
  std::array<Eigen::Matrix3d, kMaxFrames>& R = ws.R_WF;
  std::array<Eigen::Vector3d, kMaxFrames>& p = ws.p_WF;
  R[0] = X_WB_.linear();
  p[0] = X_WB_.translation();
  Eigen::Matrix3d R_WJ;
  for (int j = 0; j < dof_; ++j) {
    const JointStep& step = steps_[static_cast<size_t>(j)];
    const Eigen::Matrix3d& R_P = R[j];
    // Joint frame: the parent's pose times the fixed offset (only its translation when the
    // joint frame is not rotated, as in most arm descriptions).
    p[j + 1].noalias() = p[j] + R_P * step.p_PJ;
    const Eigen::Matrix3d* base = &R_P;
    if (step.rotated) {
      R_WJ.noalias() = R_P * step.R_PJ;
      base = &R_WJ;
    }
    if (step.prismatic) {
      R[j + 1] = *base;
      if (step.axis >= 0) {
        p[j + 1].noalias() += (step.sign * q[j]) * base->col(step.axis);
      } else {
        p[j + 1].noalias() += q[j] * (*base * step.axis_J);
      }
      continue;
    }
    const double sj = step.sign * s[j];
    switch (step.axis) {
      case 0:
        RotateLocal<0>(*base, sj, c[j], R[j + 1]);
        break;
      case 1:
        RotateLocal<1>(*base, sj, c[j], R[j + 1]);
        break;
      case 2:
        RotateLocal<2>(*base, sj, c[j], R[j + 1]);
        break;
      default:
        RotateGeneral(*base, step.axis_J, s[j], c[j], R[j + 1]);
        break;
    }
  }
}

Eigen::Isometry3d RobotModel::TipPose(const FkWorkspace& ws) const {
  const int f = description_->tip_frame;
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = ws.R_WF[f] * description_->X_FTip.linear();
  X.translation() = ws.R_WF[f] * description_->X_FTip.translation() + ws.p_WF[f];
  return X;
}

Eigen::Isometry3d RobotModel::TipPose(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  FkWorkspace ws;
  ForwardKinematics(q, ws);
  return TipPose(ws);
}

Eigen::Isometry3d RobotModel::LinkPose(const Eigen::Ref<const Eigen::VectorXd>& q,
                                       const std::string& link) const {
  const LinkFrame* l = description_->FindLink(link);
  if (l == nullptr) {
    throw std::invalid_argument("robot '" + description_->name + "' has no link '" + link +
                                "' attached to its chain");
  }
  FkWorkspace ws;
  ForwardKinematics(q, ws);
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = ws.R_WF[l->frame] * l->X_FL.linear();
  X.translation() = ws.R_WF[l->frame] * l->X_FL.translation() + ws.p_WF[l->frame];
  return X;
}

Eigen::Vector3d RobotModel::JointAxisW(const FkWorkspace& ws, int joint) const {
  FORESIGHT_DEMAND(joint >= 0 && joint < dof_);
  // The axis is fixed in the joint frame, which the motion turns about (or slides along) it: in
  // the child frame it has the same coordinates.
  return ws.R_WF[joint + 1] * steps_[static_cast<size_t>(joint)].axis_J;
}

const Eigen::Vector3d& RobotModel::JointOriginW(const FkWorkspace& ws, int joint) const {
  FORESIGHT_DEMAND(joint >= 0 && joint < dof_ && !steps_[static_cast<size_t>(joint)].prismatic);
  return ws.p_WF[joint + 1];
}

void RobotModel::SphereCentresW(const FkWorkspace& ws,
                                Eigen::Ref<Eigen::Matrix3Xd> centres_W) const {
  const std::vector<CollisionSphere>& spheres = description_->spheres;
  FORESIGHT_DEMAND(centres_W.cols() == static_cast<Eigen::Index>(spheres.size()));
  for (size_t i = 0; i < spheres.size(); ++i) {
    const CollisionSphere& s = spheres[i];
    centres_W.col(static_cast<Eigen::Index>(i)) = ws.R_WF[s.frame] * s.p_FC + ws.p_WF[s.frame];
  }
}

void RobotModel::PointsW(const FkWorkspace& ws, Eigen::Ref<Eigen::Matrix3Xd> points_W) const {
  const std::vector<BodyPoint>& points = description_->points;
  FORESIGHT_DEMAND(points_W.cols() == static_cast<Eigen::Index>(points.size()));
  for (size_t i = 0; i < points.size(); ++i) {
    const BodyPoint& b = points[i];
    points_W.col(static_cast<Eigen::Index>(i)) = ws.R_WF[b.frame] * b.p_FP + ws.p_WF[b.frame];
  }
}

double RobotModel::Lever(int joint, int frame, double radius) const {
  FORESIGHT_DEMAND(joint >= 0 && joint < dof_ && frame > joint && frame <= dof_);
  if (steps_[static_cast<size_t>(joint)].prismatic) return 1.0;
  // Rounding of the sums cannot make the bound smaller than the true distance by more than this.
  return chain_distance_[static_cast<size_t>(frame)] -
         chain_distance_[static_cast<size_t>(joint) + 1] + radius + 1e-9;
}

Eigen::AlignedBox3d RobotModel::ReachBoxW() const {
  const Eigen::Vector3d p_WJ = X_WB_ * steps_.front().p_PJ;  // first joint's frame origin
  double reach = 0.0;
  for (const CollisionSphere& s : description_->spheres) {
    reach =
        std::max(reach, chain_distance_[static_cast<size_t>(s.frame)] + s.p_FC.norm() + s.radius);
  }
  const Eigen::Vector3d half = Eigen::Vector3d::Constant(reach);
  return Eigen::AlignedBox3d(p_WJ - half, p_WJ + half);
}

}  // namespace foresight::planning
