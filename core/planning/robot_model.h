#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "core/planning/robot_description.h"

namespace foresight::planning {

// Chain frames of the largest chain: the base and one per movable joint.
inline constexpr int kMaxFrames = kMaxDof + 1;

// Scratch and output of ForwardKinematics: world poses of the chain frames (frame 0 = the base
// link, frame i = the child link of movable joint i-1). Fixed size: one per thread, never
// allocates.
struct FkWorkspace {
  std::array<Eigen::Matrix3d, kMaxFrames> R_WF;  // rotation of frame F in the world
  std::array<Eigen::Vector3d, kMaxFrames> p_WF;  // origin of frame F in the world, m
};

// A robot arm (the planning chain of a URDF, RobotDescription) mounted in the world. Immutable
// after construction; share it between threads and give each thread its own FkWorkspace. Joint
// order: the chain's movable joints from base to tip.
class RobotModel {
 public:
  // X_WB: pose of the base link in the world. Throws std::invalid_argument for a null
  // description or a mounting that is not a finite rigid transform.
  RobotModel(std::shared_ptr<const RobotDescription> description, const Eigen::Isometry3d& X_WB);

  [[nodiscard]] const RobotDescription& description() const { return *description_; }
  [[nodiscard]] const std::shared_ptr<const RobotDescription>& description_ptr() const {
    return description_;
  }
  // Pose of the base link in the world.
  [[nodiscard]] const Eigen::Isometry3d& X_WB() const { return X_WB_; }

  [[nodiscard]] int dof() const { return dof_; }
  // Chain frames: dof() + 1.
  [[nodiscard]] int num_frames() const { return dof_ + 1; }
  [[nodiscard]] const std::vector<JointInfo>& joints() const { return description_->joints; }
  [[nodiscard]] const std::vector<std::string>& joint_names() const { return joint_names_; }
  // The link that starts chain frame `frame` (the base link, or a joint's child link).
  [[nodiscard]] const std::string& frame_name(int frame) const;
  // Position limits, rad or m; -inf / +inf for continuous joints.
  [[nodiscard]] const Eigen::VectorXd& lower_limits() const { return lower_; }
  [[nodiscard]] const Eigen::VectorXd& upper_limits() const { return upper_; }
  // |velocity| and |acceleration| limits, rad/s (m/s) and rad/s^2 (m/s^2).
  [[nodiscard]] const Eigen::VectorXd& velocity_limits() const { return velocity_; }
  [[nodiscard]] const Eigen::VectorXd& acceleration_limits() const { return acceleration_; }
  // STOMP's noise standard deviation per joint (JointInfo::noise_stddev), rad or m.
  [[nodiscard]] const Eigen::VectorXd& noise_stddev() const { return noise_stddev_; }
  [[nodiscard]] bool is_continuous(int joint) const {
    return description_->joints[static_cast<size_t>(joint)].type == JointType::kContinuous;
  }

  // True when q has dof() finite entries within the limits (inclusive, +- tolerance).
  [[nodiscard]] bool WithinLimits(const Eigen::Ref<const Eigen::VectorXd>& q,
                                  double tolerance = 0.0) const;
  // Empty when q is finite and within limits, else a message naming the first offending joint.
  [[nodiscard]] std::string DescribeLimitViolation(
      const Eigen::Ref<const Eigen::VectorXd>& q) const;
  // Wraps the continuous joints of q into (-pi, pi]; the others are unchanged.
  [[nodiscard]] Eigen::VectorXd WrapContinuous(const Eigen::Ref<const Eigen::VectorXd>& q) const;
  // q with each continuous joint shifted by a multiple of 2 pi to lie within pi of `reference`,
  // so that a straight line from reference to the result takes the short way round.
  [[nodiscard]] Eigen::VectorXd UnwrapNear(
      const Eigen::Ref<const Eigen::VectorXd>& q,
      const Eigen::Ref<const Eigen::VectorXd>& reference) const;

  // World poses of the chain frames for joint vector q (size dof(), rad or m) into ws.
  // Allocation-free; q's size is checked with FORESIGHT_DEMAND.
  void ForwardKinematics(const Eigen::Ref<const Eigen::VectorXd>& q, FkWorkspace& ws) const;
  // As ForwardKinematics, with the sines s[j] and cosines c[j] of the joint values precomputed
  // (as SinCos computes them, which makes the result bit for bit ForwardKinematics'; prismatic
  // joints read q[j] instead). Lets a caller evaluate the trigonometry of many configurations
  // in one vectorisable pass.
  void ForwardKinematicsFromSinCos(const double* q, const double* s, const double* c,
                                   FkWorkspace& ws) const;
  // s[i] = sin(x[i]) and c[i] = cos(x[i]) for i < n, exactly as ForwardKinematics evaluates them
  // (about 1 ulp; NaN in, NaN out). Branch-free over the batch, so the compiler can vectorise it.
  // The three arrays must not overlap.
  static void SinCos(const double* x, double* s, double* c, int n);

  // World pose of the tip link from a filled ws, or for q (one FK pass).
  [[nodiscard]] Eigen::Isometry3d TipPose(const FkWorkspace& ws) const;
  [[nodiscard]] Eigen::Isometry3d TipPose(const Eigen::Ref<const Eigen::VectorXd>& q) const;
  // World pose of any link attached to the chain, for q. Throws std::invalid_argument for a
  // link that is not.
  [[nodiscard]] Eigen::Isometry3d LinkPose(const Eigen::Ref<const Eigen::VectorXd>& q,
                                           const std::string& link) const;

  // Unit axis of movable joint `joint` in the world and the world origin of its joint frame,
  // from ws filled by ForwardKinematics.
  [[nodiscard]] Eigen::Vector3d JointAxisW(const FkWorkspace& ws, int joint) const;
  [[nodiscard]] const Eigen::Vector3d& JointOriginW(const FkWorkspace& ws, int joint) const;

  // Collision spheres sorted by frame; sphere_range(f) = [begin, end) of frame f's spheres.
  [[nodiscard]] const std::vector<CollisionSphere>& spheres() const {
    return description_->spheres;
  }
  [[nodiscard]] std::pair<int, int> sphere_range(int frame) const { return sphere_range_[frame]; }
  // Interference sample points sorted by frame; point_range(f) as for spheres.
  [[nodiscard]] const std::vector<BodyPoint>& points() const { return description_->points; }
  [[nodiscard]] std::pair<int, int> point_range(int frame) const { return point_range_[frame]; }
  // World centres of all spheres (3 x spheres().size(), frame-sorted order) from a filled ws.
  void SphereCentresW(const FkWorkspace& ws, Eigen::Ref<Eigen::Matrix3Xd> centres_W) const;
  // World positions of all interference points (3 x points().size()) from a filled ws.
  void PointsW(const FkWorkspace& ws, Eigen::Ref<Eigen::Matrix3Xd> points_W) const;

  // Largest distance, m, that a point fixed in frame `frame` within `radius` of the frame's
  // origin (m) can be from the origin of movable joint `joint`'s frame (joint < frame), for every
  // configuration: bounds how far it moves per unit of joint `joint` (per rad or per m).
  [[nodiscard]] double Lever(int joint, int frame, double radius) const;

  // Axis-aligned box, world frame, that contains every sphere for every joint configuration
  // (a reach ball about the first joint's origin plus the largest sphere radius), m.
  [[nodiscard]] Eigen::AlignedBox3d ReachBoxW() const;

 private:
  // How FK moves through one joint (derived from ChainJoint once).
  struct JointStep {
    Eigen::Matrix3d R_PJ;
    Eigen::Vector3d p_PJ;
    bool rotated = false;  // R_PJ is not the identity
    int axis = -1;         // 0, 1, 2: the axis is +-x, +-y, +-z; -1: general
    double sign = 1.0;     // of the coordinate axis
    Eigen::Vector3d axis_J;
    bool prismatic = false;
  };

  std::shared_ptr<const RobotDescription> description_;
  Eigen::Isometry3d X_WB_;
  int dof_ = 0;
  std::vector<JointStep> steps_;
  std::vector<std::string> joint_names_;
  std::vector<std::string> frame_names_;
  Eigen::VectorXd lower_, upper_, velocity_, acceleration_, noise_stddev_;
  // chain_distance_[f]: bound of the distance from the first joint's origin to frame f's origin.
  std::vector<double> chain_distance_;
  std::vector<std::pair<int, int>> sphere_range_;
  std::vector<std::pair<int, int>> point_range_;
};

}  // namespace foresight::planning
