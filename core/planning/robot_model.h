#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <string>
#include <utility>
#include <vector>

namespace foresight::planning {

// Number of actuated joints of the PR2 right arm.
inline constexpr int kArmDof = 7;

// Link frames computed by forward kinematics, in chain order. Each frame coincides with the URDF
// link frame of the same name (PR2 pr2_description): x along the arm at the zero configuration.
enum class ArmFrame : int {
  kTorsoLift = 0,  // torso_lift_link (moves with the torso, not with the arm joints)
  kShoulderPan,    // r_shoulder_pan_link   (after joint 0, r_shoulder_pan_joint)
  kShoulderLift,   // r_shoulder_lift_link  (after joint 1)
  kUpperArmRoll,   // r_upper_arm_roll_link = r_upper_arm_link (after joint 2)
  kElbowFlex,      // r_elbow_flex_link     (after joint 3)
  kForearmRoll,    // r_forearm_roll_link = r_forearm_link (after joint 4, continuous)
  kWristFlex,      // r_wrist_flex_link     (after joint 5)
  kWristRoll,      // r_wrist_roll_link = r_gripper_palm_link (after joint 6, continuous)
  kToolFrame,      // r_gripper_tool_frame, 0.18 m along x of the palm
};
inline constexpr int kNumArmFrames = 9;

// Where the robot stands. X_WB is the planar pose of base_footprint in the world.
struct RobotPlacement {
  double x = 0.0;      // base_footprint origin along world x, m
  double y = 0.0;      // base_footprint origin along world y, m
  double yaw = 0.0;    // base heading about world z, rad
  double torso = 0.0;  // torso_lift_joint position, m, within [0, 0.33]
};

// Options of the arm model that are not joint positions.
struct RobotModelParams {
  double finger_angle =
      0.0;  // r_gripper_l_finger_joint (mirrored on the right), rad, in [0, 0.548]
  double point_spacing = 0.05;  // spacing of interference points along link axes, m (> 0)
};

// A collision sphere rigidly attached to one arm frame.
struct CollisionSphere {
  std::string name;                                // e.g. "ua0", after the SBPL PR2 sphere model
  int frame = 0;                                   // ArmFrame index the centre is fixed in
  Eigen::Vector3d p_FC = Eigen::Vector3d::Zero();  // centre in that frame, m
  double radius = 0.0;                             // m
  bool check_static = true;  // false: never tested against static obstacles (see robot_model.cc)
};

// A point on the robot structure at which the interference (human occupancy) cost is sampled.
struct BodyPoint {
  int frame = 0;                                   // ArmFrame index
  Eigen::Vector3d p_FP = Eigen::Vector3d::Zero();  // position in that frame, m
};

// Scratch and output of ForwardKinematics: world poses of every ArmFrame. One per thread.
struct FkWorkspace {
  std::array<Eigen::Matrix3d, kNumArmFrames> R_WF;  // rotation of frame F in the world
  std::array<Eigen::Vector3d, kNumArmFrames> p_WF;  // origin of frame F in the world, m
};

// The PR2 right arm (URDF numbers, see reference/models.md 1.1-1.2) mounted on a placed base.
// Immutable after construction; share it between threads and give each thread its own
// FkWorkspace. Joint order: shoulder pan, shoulder lift, upper-arm roll, elbow flex,
// forearm roll (continuous), wrist flex, wrist roll (continuous).
class RobotModel {
 public:
  // Throws std::invalid_argument for a non-finite placement, a torso outside [0, 0.33] m or
  // out-of-range params.
  explicit RobotModel(const RobotPlacement& placement, const RobotModelParams& params = {});

  [[nodiscard]] const RobotPlacement& placement() const { return placement_; }
  [[nodiscard]] const RobotModelParams& params() const { return params_; }
  // Pose of base_footprint in the world.
  [[nodiscard]] const Eigen::Isometry3d& X_WB() const { return X_WB_; }

  [[nodiscard]] static const std::array<const char*, kArmDof>& joint_names();
  [[nodiscard]] static const char* frame_name(int frame);
  // Position limits, rad; -inf / +inf for the continuous joints.
  [[nodiscard]] const Eigen::VectorXd& lower_limits() const { return lower_; }
  [[nodiscard]] const Eigen::VectorXd& upper_limits() const { return upper_; }
  // Velocity limits, rad/s (URDF values, i.e. 0.6 x the tested maxima).
  [[nodiscard]] const Eigen::VectorXd& velocity_limits() const { return velocity_; }
  [[nodiscard]] static bool is_continuous(int joint) { return joint == 4 || joint == 6; }

  // True when q has kArmDof finite entries within the limits (inclusive, +- tolerance rad).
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

  // World poses of all ArmFrames for joint vector q (size kArmDof, rad) into ws.
  // Allocation-free; q's size is checked with FORESIGHT_DEMAND.
  void ForwardKinematics(const Eigen::Ref<const Eigen::VectorXd>& q, FkWorkspace& ws) const;
  // As ForwardKinematics, from the sines s[j] and cosines c[j] of the kArmDof joint angles (as
  // SinCos computes them, which makes the result bit for bit ForwardKinematics'). Lets a caller
  // evaluate the trigonometry of many configurations in one vectorisable pass.
  void ForwardKinematicsFromSinCos(const double* s, const double* c, FkWorkspace& ws) const;
  // s[i] = sin(x[i]) and c[i] = cos(x[i]) for i < n, exactly as ForwardKinematics evaluates them
  // (about 1 ulp; NaN in, NaN out). Branch-free over the batch, so the compiler can vectorise it.
  // The three arrays must not overlap.
  static void SinCos(const double* x, double* s, double* c, int n);
  // Convenience: world pose of one frame (allocates nothing but is slower than one FK pass).
  [[nodiscard]] Eigen::Isometry3d FramePose(const Eigen::Ref<const Eigen::VectorXd>& q,
                                            ArmFrame frame) const;

  // Unit joint axis of `joint` in the world and the world origin of its joint frame, from ws
  // filled by ForwardKinematics.
  [[nodiscard]] static Eigen::Vector3d JointAxisW(const FkWorkspace& ws, int joint);
  [[nodiscard]] static const Eigen::Vector3d& JointOriginW(const FkWorkspace& ws, int joint);

  // Collision spheres sorted by frame; sphere_range(f) = [begin, end) of frame f's spheres.
  [[nodiscard]] const std::vector<CollisionSphere>& spheres() const { return spheres_; }
  [[nodiscard]] std::pair<int, int> sphere_range(int frame) const { return sphere_range_[frame]; }
  // Interference sample points sorted by frame; point_range(f) as for spheres.
  [[nodiscard]] const std::vector<BodyPoint>& points() const { return points_; }
  [[nodiscard]] std::pair<int, int> point_range(int frame) const { return point_range_[frame]; }
  // World centres of all spheres (3 x spheres().size(), frame-sorted order) from a filled ws.
  void SphereCentresW(const FkWorkspace& ws, Eigen::Ref<Eigen::Matrix3Xd> centres_W) const;
  // World positions of all interference points (3 x points().size()) from a filled ws.
  void PointsW(const FkWorkspace& ws, Eigen::Ref<Eigen::Matrix3Xd> points_W) const;

  // Axis-aligned box, world frame, that contains every sphere for every joint configuration
  // (shoulder-centred reach ball plus the largest sphere radius), m.
  [[nodiscard]] Eigen::AlignedBox3d ReachBoxW() const;

 private:
  void AddSphere(const char* name, ArmFrame frame, double x, double y, double z, double r,
                 bool check_static = true);
  void Finalise();

  RobotPlacement placement_;
  RobotModelParams params_;
  Eigen::Isometry3d X_WB_;
  Eigen::Matrix3d R_WT_;  // torso_lift_link rotation in the world
  Eigen::Vector3d p_WT_;  // torso_lift_link origin in the world
  Eigen::VectorXd lower_, upper_, velocity_;
  std::vector<CollisionSphere> spheres_;
  std::vector<BodyPoint> points_;
  std::array<std::pair<int, int>, kNumArmFrames> sphere_range_{};
  std::array<std::pair<int, int>, kNumArmFrames> point_range_{};
};

}  // namespace foresight::planning
