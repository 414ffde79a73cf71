#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <random>
#include <stdexcept>

#include "core/planning/inverse_kinematics.h"
#include "tests/testing/robots.h"

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;

TEST(InverseKinematicsTest, ReachesForwardKinematicsTargetsWithinLimits) {
  const RobotModel robot = testing::Pr2Model(0.2, -0.1, 0.3, 0.15);
  std::mt19937_64 rng(4);
  for (int trial = 0; trial < 10; ++trial) {
    Eigen::VectorXd q(robot.dof());
    for (int j = 0; j < robot.dof(); ++j) {
      const double lo = robot.is_continuous(j) ? -3.0 : robot.lower_limits()[j];
      const double hi = robot.is_continuous(j) ? 3.0 : robot.upper_limits()[j];
      q[j] = std::uniform_real_distribution<double>(lo, hi)(rng);
    }
    const Eigen::Isometry3d X = robot.TipPose(q);
    IkTarget target;
    target.p_W = X.translation();
    if (trial % 2 == 1) target.tool_axis_W = X.linear().col(0);
    const IkResult r = SolveIk(robot, target, Eigen::VectorXd::Zero(robot.dof()));
    ASSERT_TRUE(r.success) << r.message;
    EXPECT_TRUE(robot.WithinLimits(r.q));
    const Eigen::Isometry3d reached = robot.TipPose(r.q);
    EXPECT_LT((reached.translation() - target.p_W).norm(), 1e-4);
    if (target.tool_axis_W) {
      EXPECT_GT(reached.linear().col(0).dot(*target.tool_axis_W), std::cos(0.011));
    }
    // Deterministic for a seed.
    const IkResult again = SolveIk(robot, target, Eigen::VectorXd::Zero(robot.dof()));
    EXPECT_EQ(again.q, r.q);
  }
}

TEST(InverseKinematicsTest, ReportsUnreachableTargetsAndRejectedSolutions) {
  const RobotModel robot = testing::Pr2Model();
  IkTarget far;
  far.p_W = Eigen::Vector3d(3.0, 0.0, 1.0);  // 3 m away; the arm reaches about 1 m
  IkParams params;
  params.attempts = 4;
  const IkResult r = SolveIk(robot, far, Eigen::VectorXd::Zero(robot.dof()), params);
  EXPECT_FALSE(r.success);
  EXPECT_GT(r.position_error, 1.5);
  EXPECT_THAT(r.message, HasSubstr("no accepted solution"));
  IkTarget near;
  near.p_W = robot.TipPose(Eigen::VectorXd::Zero(robot.dof())).translation();
  const IkResult rejected = SolveIk(robot, near, Eigen::VectorXd::Zero(robot.dof()), params,
                                    [](const Eigen::VectorXd&) { return false; });
  EXPECT_FALSE(rejected.success);
  EXPECT_EQ(rejected.solutions_found, 0);
}

TEST(InverseKinematicsTest, RejectsBadArguments) {
  const RobotModel robot = testing::Pr2Model();
  IkTarget t;
  EXPECT_THROW(static_cast<void>(SolveIk(robot, t, Eigen::VectorXd::Zero(6))),
               std::invalid_argument);
  t.p_W.x() = std::nan("");
  EXPECT_THROW(static_cast<void>(SolveIk(robot, t, Eigen::VectorXd::Zero(robot.dof()))),
               std::invalid_argument);
  IkParams params;
  params.attempts = 0;
  t.p_W.setZero();
  EXPECT_THROW(static_cast<void>(SolveIk(robot, t, Eigen::VectorXd::Zero(robot.dof()), params)),
               std::invalid_argument);
}

}  // namespace
}  // namespace foresight::planning
