#pragma once

#include <Eigen/Core>
#include <string>

namespace foresight::planning {

// A time-parameterised joint trajectory, as trajectory_msgs/JointTrajectory carries one: per
// point a time, positions, velocities and accelerations (rows = joints, cols = points).
//
// Interpolation: between consecutive points the trajectory is the cubic polynomial that has the
// two points' positions and velocities (cubic Hermite). The points come from a C2 cubic spline,
// so that cubic also has the points' accelerations at both ends: a controller interpolating
// (position, velocity, acceleration) with quintics, as ROS's joint_trajectory_controller does,
// reproduces it exactly. Sample() evaluates it.
struct TimedTrajectory {
  Eigen::VectorXd times;          // s from the trajectory's start, times[0] = 0, increasing
  Eigen::MatrixXd positions;      // rad or m
  Eigen::MatrixXd velocities;     // rad/s or m/s
  Eigen::MatrixXd accelerations;  // rad/s^2 or m/s^2

  [[nodiscard]] int joints() const { return static_cast<int>(positions.rows()); }
  [[nodiscard]] int points() const { return static_cast<int>(positions.cols()); }
  [[nodiscard]] double duration() const { return times.size() ? times[times.size() - 1] : 0.0; }
  [[nodiscard]] bool empty() const { return positions.cols() == 0; }

  // Position, velocity and acceleration at time t (s; clamped to [0, duration()]: before the
  // start the first point, after the end the last point at rest). q must have joints()
  // entries; v and a may be null, and are resized to joints() (allocation-free once they are).
  void Sample(double t, Eigen::Ref<Eigen::VectorXd> q, Eigen::VectorXd* v = nullptr,
              Eigen::VectorXd* a = nullptr) const;
  // Largest |velocity| and |acceleration| of joint j over segment i (points i, i+1) of the
  // interpolation, and the lowest and highest position (exact extrema of the cubic).
  struct SegmentBounds {
    double min_q, max_q, max_abs_v, max_abs_a;
  };
  [[nodiscard]] SegmentBounds Bounds(int segment, int joint) const;
  // The part from time t on, as a trajectory of its own (times from t): the state at t, then the
  // points after it. Its interpolation is this one's, shifted (a cubic cut at t is the cubic
  // through its values and slopes at the cut). At or after the end: the last point at rest.
  [[nodiscard]] TimedTrajectory Remainder(double t) const;
};

// Limits and scaling of a time parameterisation. The scales are MoveIt's
// max_velocity_scaling_factor and max_acceleration_scaling_factor.
struct TimingParams {
  double velocity_scale = 1.0;      // fraction of every joint's velocity limit, (0, 1]
  double acceleration_scale = 1.0;  // fraction of every joint's acceleration limit, (0, 1]
  // Longest stretch of the speed profile tried before giving up (>= 1): a plan that needs more
  // (a robot too fast to stop on the path it was given, which it would overshoot and come back
  // on) is reported outside the limits, and the replanner keeps executing the previous one.
  double max_stretch = 4.0;
};

// Outcome of TimeParameterize.
struct TimingResult {
  TimedTrajectory trajectory;
  bool within_limits = false;  // every limit holds on the whole interpolation
  double stretch = 1.0;        // duration / nominal duration
  // What set the duration: "nominal", "profile" (the per-segment limits of the speed profile), or
  // the limit ("velocity", "acceleration", "position") of joint `limiting_joint` the spline met;
  // when !within_limits, the limit still broken.
  std::string limiting = "nominal";
  int limiting_joint = -1;
};

// Times the waypoints of a plan and joins them by the C2 cubic spline through them that starts
// with velocity `v0` (the splice condition: the velocity the robot has when the plan takes
// effect) and ends at rest. The knot times follow a speed profile along the waypoints' polyline
// that respects the scaled velocity and acceleration limits per segment, ramps from v0 to a
// cruise speed and down to rest at the goal, and lasts `nominal_duration` when the limits allow
// (else as long as they need); the profile is then stretched in time, by the least factor found
// to 1%, until every joint stays within its position limits [lower, upper],
// |velocity| <= velocity_scale * velocity_limit and |acceleration| <= acceleration_scale *
// acceleration_limit over the whole interpolation (not only at the knots). Where a joint's
// spline would leave its position range near a limit, its waypoints there are drawn inward until
// it stays within. A v0 beyond the scaled velocity limits is clamped to them (the robot cannot be
// asked to continue faster than allowed). The first point is waypoints.col(0) and v0 exactly.
// Throws std::invalid_argument for fewer than 2 waypoints, size mismatches, non-finite input, a
// non-positive duration or limit, or scales outside (0, 1].
[[nodiscard]] TimingResult TimeParameterize(
    const Eigen::Ref<const Eigen::MatrixXd>& waypoints, const Eigen::Ref<const Eigen::VectorXd>& v0,
    double nominal_duration, const Eigen::Ref<const Eigen::VectorXd>& lower,
    const Eigen::Ref<const Eigen::VectorXd>& upper,
    const Eigen::Ref<const Eigen::VectorXd>& velocity_limit,
    const Eigen::Ref<const Eigen::VectorXd>& acceleration_limit, const TimingParams& params = {});

}  // namespace foresight::planning
