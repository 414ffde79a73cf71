#include "core/planning/time_parameterization.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>

namespace foresight::planning {
namespace {

struct Limits {
  Eigen::VectorXd lower, upper, velocity, acceleration;
};

Limits ArmLimits() {
  Limits l;
  l.lower = Eigen::Vector3d(-2.0, -0.5, -3.0);
  l.upper = Eigen::Vector3d(0.7, 1.4, 3.0);
  l.velocity = Eigen::Vector3d(2.0, 1.0, 3.0);
  l.acceleration = Eigen::Vector3d(5.0, 2.0, 8.0);
  return l;
}

// A smooth random path within the limits, as STOMP returns them.
Eigen::MatrixXd RandomPath(const Limits& l, int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  Eigen::MatrixXd path(l.lower.size(), n);
  for (Eigen::Index j = 0; j < path.rows(); ++j) {
    std::uniform_real_distribution<double> u(l.lower[j], l.upper[j]);
    const double a = u(rng);
    const double b = u(rng);
    const double wiggle =
        0.2 * (l.upper[j] - l.lower[j]) * std::uniform_real_distribution<double>(-1, 1)(rng);
    for (int i = 0; i < n; ++i) {
      const double s = static_cast<double>(i) / (n - 1);
      path(j, i) =
          std::clamp(a + (b - a) * s + wiggle * std::sin(3.14159 * s), l.lower[j], l.upper[j]);
    }
  }
  return path;
}

// Samples the documented interpolation every millisecond and checks every limit.
void ExpectWithinLimits(const TimedTrajectory& t, const Limits& l, const TimingParams& p) {
  const Eigen::Index dof = t.positions.rows();
  Eigen::VectorXd q(dof), v(dof), a(dof);
  for (double time = 0.0; time <= t.duration() + 1e-12; time += 1e-3) {
    t.Sample(time, q, &v, &a);
    for (Eigen::Index j = 0; j < dof; ++j) {
      ASSERT_GE(q[j], l.lower[j] - 1e-9) << "joint " << j << " at " << time;
      ASSERT_LE(q[j], l.upper[j] + 1e-9) << "joint " << j << " at " << time;
      ASSERT_LE(std::abs(v[j]), p.velocity_scale * l.velocity[j] * (1 + 1e-9)) << j << " " << time;
      ASSERT_LE(std::abs(a[j]), p.acceleration_scale * l.acceleration[j] * (1 + 1e-9))
          << j << " " << time;
    }
  }
}

TEST(TimeParameterizeTest, RandomPathsStayWithinEveryLimitBetweenPoints) {
  const Limits l = ArmLimits();
  for (uint64_t seed = 1; seed <= 40; ++seed) {
    const Eigen::MatrixXd path = RandomPath(l, 32, seed);
    TimingParams p;
    p.velocity_scale = seed % 3 == 0 ? 0.5 : 1.0;
    p.acceleration_scale = seed % 4 == 0 ? 0.3 : 1.0;
    const TimingResult r = TimeParameterize(path, Eigen::Vector3d::Zero(), 1.0, l.lower, l.upper,
                                            l.velocity, l.acceleration, p);
    ASSERT_TRUE(r.within_limits) << "seed " << seed << ": " << r.limiting;
    ASSERT_EQ(r.trajectory.points(), 32);
    EXPECT_EQ(r.trajectory.positions.col(0), path.col(0));
    EXPECT_EQ(r.trajectory.positions.col(31), path.col(31));
    EXPECT_EQ(r.trajectory.velocities.col(31), Eigen::Vector3d::Zero());
    EXPECT_GE(r.trajectory.duration(), 1.0);
    ExpectWithinLimits(r.trajectory, l, p);
  }
}

TEST(TimeParameterizeTest, ScalesLengthenTheTrajectoryTheyBind) {
  Limits l = ArmLimits();
  l.acceleration *= 100.0;  // velocity-bound
  const Eigen::MatrixXd path = RandomPath(l, 20, 5);
  TimingParams full;
  TimingParams half;
  half.velocity_scale = 0.5;
  const TimingResult a = TimeParameterize(path, Eigen::Vector3d::Zero(), 0.1, l.lower, l.upper,
                                          l.velocity, l.acceleration, full);
  const TimingResult b = TimeParameterize(path, Eigen::Vector3d::Zero(), 0.1, l.lower, l.upper,
                                          l.velocity, l.acceleration, half);
  ASSERT_TRUE(a.within_limits && b.within_limits);
  EXPECT_EQ(a.limiting, "velocity");
  EXPECT_GE(a.limiting_joint, 0);
  // A pure time stretch: half the speed takes twice as long, to the 1% search tolerance.
  EXPECT_NEAR(b.trajectory.duration() / a.trajectory.duration(), 2.0, 0.03);
  // A generous nominal duration is kept as it is.
  const TimingResult slow = TimeParameterize(path, Eigen::Vector3d::Zero(), 100.0, l.lower, l.upper,
                                             l.velocity, l.acceleration, full);
  EXPECT_NEAR(slow.trajectory.duration(), 100.0, 1e-9);
  EXPECT_EQ(slow.limiting, "nominal");
}

TEST(TimeParameterizeTest, StartsWithTheGivenVelocityAndIsC2) {
  const Limits l = ArmLimits();
  const Eigen::MatrixXd path = RandomPath(l, 16, 9);
  const Eigen::Vector3d v0(0.4, -0.3, 1.0);
  const TimingResult r =
      TimeParameterize(path, v0, 2.0, l.lower, l.upper, l.velocity, l.acceleration);
  ASSERT_TRUE(r.within_limits);
  const TimedTrajectory& t = r.trajectory;
  EXPECT_EQ(t.velocities.col(0), v0);
  // Velocity and acceleration are continuous at every interior point (C2 spline): the two
  // segments meeting there agree.
  Eigen::VectorXd q(3), v_before(3), a_before(3), v_after(3), a_after(3);
  for (int i = 1; i + 1 < t.points(); ++i) {
    t.Sample(t.times[i] - 1e-9, q, &v_before, &a_before);
    t.Sample(t.times[i] + 1e-9, q, &v_after, &a_after);
    EXPECT_LT((v_before - v_after).norm(), 1e-6) << i;
    EXPECT_LT((a_before - a_after).norm(), 1e-5) << i;
    EXPECT_LT((a_after - t.accelerations.col(i)).norm(), 1e-5) << i;
  }
  // The velocities are the derivative of the positions.
  const double h = 1e-6;
  for (double time = 0.05; time < t.duration(); time += 0.1) {
    Eigen::VectorXd q0(3), q1(3), v(3);
    t.Sample(time - h, q0);
    t.Sample(time + h, q1);
    t.Sample(time, q, &v);
    EXPECT_LT(((q1 - q0) / (2 * h) - v).norm(), 1e-6) << time;
  }
}

TEST(TimeParameterizeTest, AQuinticThroughEachSegmentsEndStatesReproducesIt) {
  const Limits l = ArmLimits();
  const TimingResult r = TimeParameterize(RandomPath(l, 12, 2), Eigen::Vector3d::Zero(), 1.5,
                                          l.lower, l.upper, l.velocity, l.acceleration);
  const TimedTrajectory& t = r.trajectory;
  for (int i = 0; i + 1 < t.points(); ++i) {
    const double T = t.times[i + 1] - t.times[i];
    for (int j = 0; j < 3; ++j) {
      // The quintic a controller builds from (p, v, a) at both ends.
      const double p0 = t.positions(j, i), v0 = t.velocities(j, i), a0 = t.accelerations(j, i);
      const double p1 = t.positions(j, i + 1), v1 = t.velocities(j, i + 1);
      const double a1 = t.accelerations(j, i + 1);
      const double c3 =
          (20 * (p1 - p0) - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T * T) / (2 * T * T * T);
      const double c4 = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T * T) /
                        (2 * T * T * T * T);
      const double c5 =
          (12 * (p1 - p0) - 6 * (v1 + v0) * T - (a0 - a1) * T * T) / (2 * T * T * T * T * T);
      for (const double f : {0.25, 0.5, 0.75}) {
        const double s = f * T;
        const double quintic = p0 + v0 * s + 0.5 * a0 * s * s + c3 * s * s * s +
                               c4 * s * s * s * s + c5 * s * s * s * s * s;
        Eigen::VectorXd q(3);
        t.Sample(t.times[i] + s, q);
        EXPECT_NEAR(quintic, q[j], 1e-9) << "segment " << i << " joint " << j;
      }
    }
  }
}

TEST(TimeParameterizeTest, WaypointsHeldAtALimitDoNotOvershootIt) {
  const Limits l = ArmLimits();
  // Joint 1 runs into its upper limit, stays there, and leaves it: the waypoints STOMP returns
  // when it clamps a rollout.
  Eigen::MatrixXd path(3, 24);
  for (int i = 0; i < 24; ++i) {
    const double s = i / 23.0;
    path(0, i) = -1.0 + s;
    path(1, i) = std::min(l.upper[1], 0.2 + 3.0 * std::sin(3.14159 * s));
    path(2, i) = 0.5;
  }
  const TimingResult r = TimeParameterize(path, Eigen::Vector3d::Zero(), 2.0, l.lower, l.upper,
                                          l.velocity, l.acceleration);
  ASSERT_TRUE(r.within_limits) << r.limiting;
  ExpectWithinLimits(r.trajectory, l, TimingParams{});
  EXPECT_EQ(r.trajectory.positions.col(0), path.col(0));
  EXPECT_EQ(r.trajectory.positions.col(23), path.col(23));
}

TEST(TimeParameterizeTest, ASampleBeyondTheEndHoldsTheGoalAtRest) {
  const Limits l = ArmLimits();
  const TimingResult r = TimeParameterize(RandomPath(l, 8, 4), Eigen::Vector3d::Zero(), 1.0,
                                          l.lower, l.upper, l.velocity, l.acceleration);
  Eigen::VectorXd q(3), v(3), a(3);
  r.trajectory.Sample(r.trajectory.duration() + 5.0, q, &v, &a);
  EXPECT_EQ(q, r.trajectory.positions.col(7));
  EXPECT_EQ(v, Eigen::Vector3d::Zero());
  r.trajectory.Sample(-1.0, q, &v);
  EXPECT_EQ(q, r.trajectory.positions.col(0));
}

TEST(TimeParameterizeTest, RefusesBadInput) {
  const Limits l = ArmLimits();
  const Eigen::MatrixXd path = RandomPath(l, 8, 1);
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  EXPECT_THROW((void)TimeParameterize(path.leftCols(1), zero, 1.0, l.lower, l.upper, l.velocity,
                                      l.acceleration),
               std::invalid_argument);
  EXPECT_THROW((void)TimeParameterize(path, Eigen::Vector2d::Zero(), 1.0, l.lower, l.upper,
                                      l.velocity, l.acceleration),
               std::invalid_argument);
  EXPECT_THROW(
      (void)TimeParameterize(path, zero, 0.0, l.lower, l.upper, l.velocity, l.acceleration),
      std::invalid_argument);
  Eigen::MatrixXd nan = path;
  nan(1, 3) = std::nan("");
  EXPECT_THROW((void)TimeParameterize(nan, zero, 1.0, l.lower, l.upper, l.velocity, l.acceleration),
               std::invalid_argument);
  TimingParams p;
  p.velocity_scale = 0.0;
  EXPECT_THROW(
      (void)TimeParameterize(path, zero, 1.0, l.lower, l.upper, l.velocity, l.acceleration, p),
      std::invalid_argument);
  p.velocity_scale = 1.5;
  EXPECT_THROW(
      (void)TimeParameterize(path, zero, 1.0, l.lower, l.upper, l.velocity, l.acceleration, p),
      std::invalid_argument);
  EXPECT_THROW(
      (void)TimeParameterize(path, zero, 1.0, l.lower, l.upper, -l.velocity, l.acceleration),
      std::invalid_argument);
}

}  // namespace
}  // namespace foresight::planning
