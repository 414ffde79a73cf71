#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "core/motion/trajectory.h"

namespace foresight::motion {

// A capsule: the set of points within `radius` of the segment [a, b]. Frame as stated by the
// function that returns it.
struct Capsule {
  Eigen::Vector3d a = Eigen::Vector3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  double radius = 0.0;  // m
};

// Parameters of the 12-DoF human model (the authors' "Herakles" model: pelvis free-flyer with
// yaw, 3-DoF lumbar joint, 3-DoF right shoulder, prismatic upper-arm stretch, elbow flexion).
// Lengths in metres, in the pelvis frame of the zero (T-) pose: x forward, y left, z up. The
// defaults are the Herakles values (reference/models.md 2.2, 2.3); the trunk capsules (pelvis,
// lower torso, chest, neck, head) are fixed fits of the Herakles primitives in that frame.
struct HumanModelParams {
  // Lumbar joint (TorsoX/Y/Z) position in the pelvis frame.
  Eigen::Vector3d p_PL = Eigen::Vector3d(0.037432, 0.0, 0.139749);
  // Neck/head joint position in the pelvis frame (moves with the torso; reported by
  // JointPositions, the head DoFs stay at zero).
  Eigen::Vector3d p_PN = Eigen::Vector3d(0.023497, 0.0, 0.593966);
  // Right shoulder joint position in the pelvis frame (zero pose). The left shoulder mirrors it
  // (y -> -y).
  Eigen::Vector3d p_PS = Eigen::Vector3d(-0.0112, -0.23982, 0.428571);
  // Right elbow position in the pelvis frame at zero pose and rArmTrans = 0.
  Eigen::Vector3d p_PE = Eigen::Vector3d(-0.007033, -0.446428, 0.430224);
  // Right wrist position in the pelvis frame at zero pose and rArmTrans = 0.
  Eigen::Vector3d p_PW = Eigen::Vector3d(-0.004259, -0.697, 0.43478);
  // Right hip joint centre in the pelvis frame (the left mirrors it, y -> -y); Herakles rHip.
  Eigen::Vector3d p_PH = Eigen::Vector3d(0.0225, -0.1010, -0.0860);
  // Palm centre past the wrist along the forearm, m (de Leva's wrist to third knuckle, 0.086 for
  // a 1.74 m man, at the model's 1.87 m).
  double palm_length = 0.09;
  // Hand length past the wrist along the forearm, m (to the fingertips; the Herakles hand
  // boxes reach 0.21 past the wrist). The hand capsule's far end reaches this point.
  double hand_length = 0.21;
  // Whether the upper-arm capsule stretches with rArmTrans (true covers the elbow gap the
  // authors' rigid humerus left).
  bool stretch_upper_arm = true;
  // Capsule radii, m.
  double pelvis_radius = 0.13;     // Herakles pelvis oval 0.182 x 0.160 (lateral x AP)
  double torso_radius = 0.14;      // lower torso, Herakles oval AP half-depth 0.1415
  double chest_radius = 0.10;      // chest/shoulder girdle, Herakles box half-depth 0.102
  double neck_radius = 0.0737;     // Herakles neck cylinder
  double head_radius = 0.13;       // Herakles head sphere
  double upper_arm_radius = 0.06;  // Herakles humerus oval 0.053 x 0.0675
  double forearm_radius = 0.053;   // Herakles radius cylinder
  double hand_radius = 0.05;       // Herakles hand boxes, half-diagonal ~0.058
  // Left arm at rest, fixed relative to the chest: shoulder angle down from the T-pose (rad,
  // pi/2 = hanging straight down), forward elbow flexion (rad) and upper-arm stretch (m).
  double left_shoulder_down = 1.35;
  double left_elbow_flexion = 0.35;
  double left_arm_trans = 0.10;
  // rArmTrans (m) up to which the stretching upper arm's surface points keep the requested
  // spacing; beyond it the axial spacing grows in proportion (the data span 0.07-0.13).
  double sampling_arm_trans_max = 0.15;
};

// The rigid bodies of the human model; every point of the body moves with one of them (the left
// arm and the head are fixed on the torso).
enum class HumanBody { kPelvis, kTorso, kUpperArm, kForearm };

// A point rigidly attached to one body: p_B is where it sits in the pelvis frame of the zero
// (T-) pose at rArmTrans = 0 (the frame HumanModelParams' points are given in), m.
struct BodyPoint {
  HumanBody body = HumanBody::kPelvis;
  Eigen::Vector3d p_B = Eigen::Vector3d::Zero();
};

// Forward kinematics and body geometry of the 12-DoF human. Immutable for its users and
// thread-safe (the surface-point layouts it caches per step are guarded internally).
// Configuration vectors q have kHumanDof entries in HumanDof order (m, rad); positions are in
// the world (recording) frame the pelvis translation is expressed in.
//
// Kinematics: X_WP = Trans(PelvisTransX/Y/Z) * RotZ(PelvisRotZ); the torso turns about the lumbar
// point by RotX(TorsoX) * RotY(TorsoY) * RotZ(TorsoZ); the right upper arm about the shoulder by
// RotX(rShoulderX) * RotZ(rShoulderZ) * Rot(-y, rShoulderY); rArmTrans moves the elbow (and all
// below it) along the shoulder->elbow direction; the forearm turns about the elbow by
// RotZ(rElbowZ). Each axis is expressed in its parent's frame, in that chain order.
class HumanModel {
 public:
  // Throws std::invalid_argument for a non-positive or non-finite radius or length, or
  // coincident shoulder/elbow/wrist points.
  explicit HumanModel(const HumanModelParams& params = {});

  const HumanModelParams& params() const { return params_; }

  // World positions of the key joints for configuration q: pelvis, lumbar, neck, right shoulder,
  // elbow, wrist and hand tip (see JointNames()). Throws std::invalid_argument if q.size() != 12
  // or q holds a non-finite value.
  [[nodiscard]] std::vector<Eigen::Vector3d> JointPositions(
      const Eigen::Ref<const Eigen::VectorXd>& q) const;
  static const std::vector<std::string>& JointNames();

  // Right-hand tip position in the world frame (wrist + hand_length along the forearm).
  // Throws as JointPositions.
  [[nodiscard]] Eigen::Vector3d HandPosition(const Eigen::Ref<const Eigen::VectorXd>& q) const;

  // Named anatomical landmarks of the model, the points a body tracker's keypoints are matched
  // to (joint centres, the hip and shoulder girdle, the hand): see LandmarkNames() for the list
  // and Landmark() for where each sits.
  static const std::vector<std::string>& LandmarkNames();
  // The landmark called `name`. Throws std::invalid_argument listing the names for an unknown one.
  [[nodiscard]] BodyPoint Landmark(std::string_view name) const;
  // Index of `name` in LandmarkNames(), or -1.
  [[nodiscard]] static int LandmarkIndex(std::string_view name);

  // World positions of `points` on a person `scale` times the model's size (every length of the
  // body, rArmTrans included, multiplied about the pelvis origin; q's pelvis translation stays in
  // world metres) into p_W (cols = points). Throws std::invalid_argument for a bad q (as
  // JointPositions), a scale that is not finite and > 0, or p_W not 3 x points.size().
  void PointPositions(const Eigen::Ref<const Eigen::VectorXd>& q, double scale,
                      const std::vector<BodyPoint>& points, Eigen::Ref<Eigen::Matrix3Xd> p_W) const;
  // PointPositions and the Jacobian d p_W / d q into J_W: rows 3i..3i+2 for point i, cols = the
  // kHumanDof DoFs (m per m, m per rad). Neither allocates. Throws as PointPositions, and for J_W
  // not 3 points.size() x kHumanDof.
  void PointJacobian(const Eigen::Ref<const Eigen::VectorXd>& q, double scale,
                     const std::vector<BodyPoint>& points, Eigen::Ref<Eigen::Matrix3Xd> p_W,
                     Eigen::Ref<Eigen::MatrixXd> J_W) const;

  // The body as capsules in the world frame, in CapsuleNames() order: pelvis, lower torso,
  // chest, neck, head (a sphere: a == b), right upper arm, right forearm, right hand, left upper
  // arm, left forearm, left hand (the left arm at rest). Throws as JointPositions.
  [[nodiscard]] std::vector<Capsule> Capsules(const Eigen::Ref<const Eigen::VectorXd>& q) const;
  static const std::vector<std::string>& CapsuleNames();

  // Points on the surface of every capsule, spaced about `step` metres apart (at most `step`
  // between neighbours, at least about step / 3), cols = points, world frame, grouped by capsule
  // in Capsules() order. The layout is deterministic and rigidly attached to each body, and for
  // a given step has the same size for every q. Throws std::invalid_argument for a bad q (as
  // JointPositions) or a step that is not finite or below 0.002 m.
  [[nodiscard]] Eigen::Matrix3Xd SurfacePoints(const Eigen::Ref<const Eigen::VectorXd>& q,
                                               double step) const;

  // Number of columns SurfacePoints returns for `step` (throws as SurfacePoints for a bad step).
  [[nodiscard]] int SurfacePointCount(double step) const;
  // How many of those columns belong to each capsule, in Capsules() order (they are contiguous).
  [[nodiscard]] std::vector<int> SurfacePointsPerCapsule(double step) const;

 private:
  using Body = HumanBody;
  // A capsule in its body's frame (zero-pose pelvis coordinates) plus an orthonormal frame
  // whose z is the capsule axis, used to lay out surface points.
  struct BodyCapsule {
    Body body = Body::kPelvis;
    Eigen::Vector3d a_B = Eigen::Vector3d::Zero();
    Eigen::Vector3d b_B = Eigen::Vector3d::Zero();
    double radius = 0.0;
    bool stretches = false;  // b moves by rArmTrans along the upper-arm direction
    Eigen::Matrix3d R_BC = Eigen::Matrix3d::Identity();  // columns: e1, e2, axis
    double sampling_length = 0.0;  // segment length the axial rings are laid out for
  };
  // Surface points of one capsule: a + s * (b - a) + R_BC * offset, rows of `coeffs` = (s,
  // offset x, offset y, offset z), cols = points.
  struct CapsuleLayout {
    Eigen::Matrix4Xd coeffs;
  };
  struct SurfaceLayout {
    std::vector<CapsuleLayout> capsules;
    int total_points = 0;
  };
  // Poses of the bodies for one configuration (rotation and translation into the world).
  struct BodyPoses {
    Eigen::Isometry3d X_WP, X_WT, X_WU, X_WF;
    double arm_trans = 0.0;
  };

  BodyPoses ComputePoses(const Eigen::Ref<const Eigen::VectorXd>& q) const;
  void Points(const Eigen::Ref<const Eigen::VectorXd>& q, double scale,
              const std::vector<BodyPoint>& points, Eigen::Ref<Eigen::Matrix3Xd>* p_W,
              Eigen::Ref<Eigen::MatrixXd>* J_W) const;
  const Eigen::Isometry3d& PoseOf(const BodyPoses& poses, Body body) const;
  std::shared_ptr<const SurfaceLayout> LayoutFor(double step) const;
  std::shared_ptr<const SurfaceLayout> BuildLayout(double step) const;

  HumanModelParams params_;
  Eigen::Vector3d u_arm_;      // unit shoulder->elbow direction (upper-arm body frame)
  Eigen::Vector3d u_forearm_;  // unit elbow->wrist direction (forearm body frame)
  std::vector<BodyCapsule> body_capsules_;

  // Cached surface layouts by step, shared between copies of the model.
  struct LayoutCache {
    std::mutex mutex;
    std::map<double, std::shared_ptr<const SurfaceLayout>> by_step;
  };
  std::shared_ptr<LayoutCache> cache_;
};

}  // namespace foresight::motion
