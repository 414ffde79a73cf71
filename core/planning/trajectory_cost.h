#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <memory>
#include <string>

#include "core/planning/interference_field.h"
#include "core/planning/robot_model.h"
#include "core/planning/signed_distance_field.h"
#include "core/planning/time_parameterization.h"

namespace foresight::planning {

// Weights of the trajectory cost. Every term is a sum over waypoints.
struct CostParams {
  double obstacle_weight = 1000.0;   // per m of sphere penetration max(0, r + clearance - d)
  double clearance = 0.03;           // margin added to every sphere radius for the cost, m (>= 0)
  double smoothness_weight = 0.01;   // per (rad/s^2)^2 * s of squared joint acceleration
  double interference_weight = 1.0;  // per unit occupancy summed over the robot points
  // Per rad of joint-space path length (sum over consecutive waypoints of |q_t+1 - q_t|, the
  // Euclidean norm over the joints). Of two otherwise equal plans the shorter motion wins, and
  // between tasks the nearer goal: with the human term at zero the smoothness of two plans
  // differs by a few 0.001 (STOMP noise), while 0.1 rad of detour costs 0.005; it stays small
  // next to the interference term (one robot point in a voxel of occupancy 0.1 for one waypoint
  // costs 0.1), so a task whose path the person occupies is still given up for a longer free
  // one. A robot at its goal holds it: staying costs no length. (>= 0)
  double length_weight = 0.05;
  // Largest distance any collision-sphere centre moves between two configurations at which the
  // static obstacles are checked along a segment between waypoints, m (> 0): a 1 cm plate is not
  // stepped over. Segments along which no link can reach an obstacle (its gaps at the two ends
  // exceed how far it moves) are not sampled at all.
  double max_sphere_step = 0.01;
};

// Outcome of checking a time-parameterised trajectory against the static obstacles between its
// points (TrajectoryCost::CheckTrajectory).
struct TrajectoryCheck {
  bool valid = true;
  std::string reason;        // empty when valid: which sphere hits what, when and by how much
  double time = 0.0;         // of the first collision, s from the trajectory's start
  double penetration = 0.0;  // its depth, m
  int samples = 0;           // configurations checked
};

// Totals of one trajectory evaluation. The term values are weighted; total is their sum and
// equals the sum of the per-waypoint state costs.
struct CostBreakdown {
  double obstacle = 0.0;      // obstacle_weight * sum of sphere penetrations (with clearance)
  double smoothness = 0.0;    // smoothness_weight * sum_t sum_j acc_jt^2 * dt
  double interference = 0.0;  // interference_weight * sum of occupancy at the robot points
  double length = 0.0;        // length_weight * joint-space path length (rad)
  double total = 0.0;
  int colliding_waypoints = 0;  // waypoints where some sphere penetrates an obstacle (d < r)
  // Segments between waypoints along which some sphere penetrates an obstacle (d < r) at a
  // sample between their ends (CostParams::max_sphere_step apart).
  int colliding_segments = 0;
  int out_of_limit_waypoints = 0;  // waypoints with a joint outside its limits or not finite
  double max_penetration = 0.0;    // largest r - d over spheres and waypoints, m (0 if none)
  // Collision-free at and between the waypoints, within limits at every waypoint.
  [[nodiscard]] bool valid() const {
    return colliding_waypoints == 0 && colliding_segments == 0 && out_of_limit_waypoints == 0;
  }
};

// Where TrajectoryCost::Evaluate checks the static obstacles.
enum class SegmentCheck {
  // At the waypoints and at configurations along the joint-space segment between them, no
  // sphere centre moving more than CostParams::max_sphere_step between two: the plans that are
  // returned, and the means and candidates they come from.
  kSampled,
  // At the waypoints and, as often, along the straight line (chord) each sphere centre takes
  // between its places at two waypoints, without forward kinematics: STOMP's noisy rollouts,
  // which only steer the update (whose candidate is checked kSampled). The chord cuts a joint's
  // arc by at most (1 - cos(dq / 2)) * lever, about 6 mm for 0.1 m moved at 0.2 m: it sees
  // the thin obstacles a segment crosses at a fraction of the cost.
  kChords,
};

// Per-thread scratch of TrajectoryCost (fixed size: using it never allocates).
struct CostWorkspace {
  // Waypoints whose joint sines and cosines are computed in one batch.
  static constexpr int kBlock = 16;
  FkWorkspace fk;
  FkWorkspace fk_before;   // the previous waypoint's frames (SegmentCheck::kChords)
  FkWorkspace fk_between;  // a configuration between two waypoints
  static constexpr size_t kAngles = static_cast<size_t>(kMaxDof) * kBlock;
  std::array<double, kAngles> angles;  // joint-major per waypoint, rad or m
  std::array<double, kAngles> sin, cos;
  // Sphere centres or points of one configuration and their lookups (the loader caps both).
  static constexpr int kMaxBatch = kMaxSpheres > kMaxPoints ? kMaxSpheres : kMaxPoints;
  std::array<double, kMaxBatch> x, y, z, radius, threshold, distance;
  // Per chain frame: lower bounds of the gap (d - r) of its spheres at the previous and the
  // current waypoint, m; the frames whose segment is sampled; a configuration between waypoints.
  std::array<double, kMaxFrames> gap_before, gap_now;
  std::array<bool, kMaxFrames> sample_frame;
  std::array<double, kMaxDof> between;
};

// The planner's cost over a joint trajectory of the robot arm: static-obstacle penetration
// of the collision spheres into a precomputed signed distance field, squared accelerations, and
// interference with the human's (predicted) occupancy sampled at the robot points
// (Mainprice & Berenson 2013, V-A). Immutable and cheap to copy; evaluate concurrently with one
// CostWorkspace per thread. Evaluation allocates nothing and calls no FCL: forward kinematics is
// analytic, sphere distances are trilinear lookups, occupancy lookups are O(1).
class TrajectoryCost {
 public:
  // Throws std::invalid_argument for null robot/sdf or a negative or non-finite weight or
  // clearance. `interference` may be null (no human term).
  TrajectoryCost(std::shared_ptr<const RobotModel> robot,
                 std::shared_ptr<const SignedDistanceField> sdf, const CostParams& params,
                 std::shared_ptr<const InterferenceField> interference = nullptr);

  // A copy evaluating against another interference field (null: none).
  [[nodiscard]] TrajectoryCost WithInterference(
      std::shared_ptr<const InterferenceField> interference) const;
  // A copy with other weights (validated as in the constructor).
  [[nodiscard]] TrajectoryCost WithParams(const CostParams& params) const;

  [[nodiscard]] const RobotModel& robot() const { return *robot_; }
  [[nodiscard]] const std::shared_ptr<const RobotModel>& robot_ptr() const { return robot_; }
  [[nodiscard]] const SignedDistanceField& sdf() const { return *sdf_; }
  [[nodiscard]] const std::shared_ptr<const SignedDistanceField>& sdf_ptr() const { return sdf_; }
  [[nodiscard]] const InterferenceField* interference() const { return interference_.get(); }
  [[nodiscard]] const CostParams& params() const { return params_; }

  // Evaluates `trajectory` (rows = the robot's joints, cols = N >= 2 waypoints, rad) sampled every
  // dt seconds. Writes the per-waypoint state cost (obstacle + interference + smoothness of the
  // acceleration at that waypoint, endpoints carrying no smoothness, + half the length term of
  // each segment the waypoint ends) into state_costs (size N) and returns the totals. The static
  // obstacles are also checked between waypoints, along the straight joint-space segment, at
  // configurations no sphere centre moves more than params().max_sphere_step between (where a
  // link could collide between them at all; along the sphere centres' chords, no farther apart
  // than the clearance, with SegmentCheck::kChords): the segment's mean penetration is added to
  // the obstacle term of the waypoint ending it. Throws std::invalid_argument on a shape
  // mismatch or a non-positive dt.
  CostBreakdown Evaluate(const Eigen::Ref<const Eigen::MatrixXd>& trajectory, double dt,
                         CostWorkspace& ws, Eigen::Ref<Eigen::VectorXd> state_costs,
                         SegmentCheck segments = SegmentCheck::kSampled) const;

  // Convenience: Evaluate with internal scratch (allocates).
  [[nodiscard]] CostBreakdown Evaluate(const Eigen::Ref<const Eigen::MatrixXd>& trajectory,
                                       double dt) const;

  // Weighted obstacle and interference cost of one configuration q (one value per joint; no
  // smoothness or length term, which belong to a trajectory); sets *collides when some sphere
  // penetrates (d < r) and adds r - d maxima to *max_penetration.
  double StateCost(const Eigen::Ref<const Eigen::VectorXd>& q, CostWorkspace& ws, bool* collides,
                   double* max_penetration) const;

  // True when no sphere of q penetrates a static obstacle (d >= r) and q is within limits.
  [[nodiscard]] bool IsValid(const Eigen::Ref<const Eigen::VectorXd>& q, CostWorkspace& ws) const;

  // The final validity check of a plan: samples `trajectory` along its interpolation
  // (TimedTrajectory::Sample) so that no sphere centre moves more than params().max_sphere_step
  // between samples, and reports the first sample at which a sphere penetrates a static obstacle
  // (d < r) or a joint leaves its position limits. Throws std::invalid_argument for a trajectory
  // with another joint count.
  [[nodiscard]] TrajectoryCheck CheckTrajectory(const TimedTrajectory& trajectory,
                                                CostWorkspace& ws) const;

 private:
  // Spheres (static-checked) and points of one frame in packed form.
  struct FrameGeometry {
    Eigen::Matrix3Xd sphere_centres;  // in the frame
    Eigen::VectorXd sphere_radii;
    Eigen::Vector3d sphere_ball_centre = Eigen::Vector3d::Zero();
    double sphere_ball_radius = 0.0;  // contains every sphere of the frame
    Eigen::Matrix3Xd points;          // interference points, in the frame
    // The same centres and points as columns of x, y and z (structure of arrays), rows in order.
    Eigen::MatrixX3d sphere_columns;
    Eigen::MatrixX3d point_columns;
    Eigen::Vector3d point_ball_centre = Eigen::Vector3d::Zero();
    double point_ball_radius = 0.0;  // contains every point of the frame
    // lever[j]: how far the frame's sphere ball moves per unit of joint j (< frame), m per rad
    // or per m (RobotModel::Lever).
    std::array<double, kMaxDof> lever{};
  };
  // Unweighted obstacle and interference terms of the configuration held in fk.
  struct WaypointTerms {
    double penetration = 0.0;      // sum of max(0, r + clearance - d), m
    double occupancy = 0.0;        // sum of occupancy at the robot points
    bool collides = false;         // some sphere has d < r
    double max_penetration = 0.0;  // largest r - d, m
  };
  void ComputeTerms(CostWorkspace& ws, WaypointTerms* terms) const;
  // The sphere part of ComputeTerms for the frames in fk: every frame (only == null) or
  // those with only[f]; writes each frame's gap lower bound into gap when not null.
  void SphereTerms(const FkWorkspace& fk, CostWorkspace& ws, const bool* only, double* gap,
                   WaypointTerms* terms) const;
  void PointTerms(CostWorkspace& ws, WaypointTerms* terms) const;
  // Samples the segment from configuration a to b (ws.gap_before and ws.fk_before at a,
  // ws.gap_now and ws.fk at b) where a link could meet an obstacle, as `check` says; returns the
  // mean penetration over the samples and sets *collides. Overwrites ws.fk_between.
  double SegmentPenetration(const double* a, const double* b, SegmentCheck check, CostWorkspace& ws,
                            bool* collides, double* max_penetration) const;
  void Pack();
  static void ValidateParams(const CostParams& params);

  std::shared_ptr<const RobotModel> robot_;
  std::shared_ptr<const SignedDistanceField> sdf_;
  std::shared_ptr<const InterferenceField> interference_;
  CostParams params_;
  std::vector<FrameGeometry> frames_;  // per chain frame
};

}  // namespace foresight::planning
