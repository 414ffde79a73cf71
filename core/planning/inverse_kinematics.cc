#include "core/planning/inverse_kinematics.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>
#include <stdexcept>

namespace foresight::planning {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct Attempt {
  Eigen::VectorXd q;
  double position_error = 0.0;
  double axis_error = 0.0;
  bool converged = false;
};

Attempt Descend(const RobotModel& robot, const IkTarget& target, Eigen::VectorXd q,
                const IkParams& params) {
  FkWorkspace ws;
  const Eigen::VectorXd& lo = robot.lower_limits();
  const Eigen::VectorXd& hi = robot.upper_limits();
  const int rows = target.tool_axis_W ? 6 : 3;
  const int dof = robot.dof();
  Eigen::MatrixXd J(rows, dof);
  Eigen::VectorXd e(rows);
  Attempt a;
  for (int it = 0; it <= params.max_iterations; ++it) {
    robot.ForwardKinematics(q, ws);
    const Eigen::Isometry3d X_WT = robot.TipPose(ws);
    const Eigen::Vector3d p = X_WT.translation();
    const Eigen::Vector3d x = X_WT.linear() * target.axis_T;
    e.head<3>() = target.p_W - p;
    a.position_error = e.head<3>().norm();
    a.axis_error = 0.0;
    if (target.tool_axis_W) {
      e.tail<3>() = *target.tool_axis_W - x;
      a.axis_error = std::acos(std::clamp(x.dot(*target.tool_axis_W), -1.0, 1.0));
    }
    if (a.position_error < params.position_tolerance &&
        (!target.tool_axis_W || a.axis_error < params.axis_tolerance)) {
      a.converged = true;
      break;
    }
    if (it == params.max_iterations) break;
    for (int j = 0; j < dof; ++j) {
      const Eigen::Vector3d axis = robot.JointAxisW(ws, j);
      if (robot.joints()[static_cast<size_t>(j)].type == JointType::kPrismatic) {
        J.block<3, 1>(0, j) = axis;
        if (target.tool_axis_W) J.block<3, 1>(3, j).setZero();
        continue;
      }
      J.block<3, 1>(0, j) = axis.cross(p - robot.JointOriginW(ws, j));
      if (target.tool_axis_W) J.block<3, 1>(3, j) = axis.cross(x);
    }
    const Eigen::MatrixXd JJt =
        J * J.transpose() + params.damping * params.damping * Eigen::MatrixXd::Identity(rows, rows);
    Eigen::VectorXd dq = J.transpose() * JJt.ldlt().solve(e);
    const double norm = dq.norm();
    if (norm > params.max_step) dq *= params.max_step / norm;
    q += dq;
    for (int j = 0; j < dof; ++j) q[j] = std::clamp(q[j], lo[j], hi[j]);
  }
  a.q = robot.WrapContinuous(q);
  return a;
}

}  // namespace

IkResult SolveIk(const RobotModel& robot, const IkTarget& target,
                 const Eigen::Ref<const Eigen::VectorXd>& seed, const IkParams& params,
                 const std::function<bool(const Eigen::VectorXd&)>& accept) {
  std::ostringstream bad;
  if (params.max_iterations < 1 || params.attempts < 1 || !(params.position_tolerance > 0.0) ||
      !(params.axis_tolerance > 0.0) || !(params.damping > 0.0) || !(params.max_step > 0.0)) {
    bad << "IkParams: iterations and attempts must be >= 1 and tolerances, damping and max_step "
           "positive";
  } else if (seed.size() != robot.dof() || !seed.allFinite()) {
    bad << "SolveIk: seed must hold " << robot.dof() << " finite values, got " << seed.size();
  } else if (!target.axis_T.allFinite() || !(target.axis_T.norm() > 1e-9)) {
    bad << "SolveIk: the tip axis must be finite and non-zero";
  } else if (!target.p_W.allFinite() ||
             (target.tool_axis_W &&
              !(target.tool_axis_W->allFinite() && target.tool_axis_W->norm() > 1e-9))) {
    bad << "SolveIk: target must be finite (and the axis non-zero)";
  }
  if (!bad.str().empty()) throw std::invalid_argument(bad.str());
  IkTarget unit = target;
  if (unit.tool_axis_W) unit.tool_axis_W->normalize();
  unit.axis_T.normalize();

  std::mt19937_64 rng(params.seed);
  const Eigen::VectorXd& lo = robot.lower_limits();
  const Eigen::VectorXd& hi = robot.upper_limits();
  IkResult result;
  double best_distance = std::numeric_limits<double>::infinity();
  double best_error = std::numeric_limits<double>::infinity();
  for (int k = 0; k < params.attempts; ++k) {
    Eigen::VectorXd start(robot.dof());
    if (k == 0) {
      for (int j = 0; j < robot.dof(); ++j) start[j] = std::clamp(seed[j], lo[j], hi[j]);
    } else {
      for (int j = 0; j < robot.dof(); ++j) {
        const double a = robot.is_continuous(j) ? -kPi : lo[j];
        const double b = robot.is_continuous(j) ? kPi : hi[j];
        start[j] = std::uniform_real_distribution<double>(a, b)(rng);
      }
    }
    const Attempt attempt = Descend(robot, unit, start, params);
    const double error = attempt.position_error + 0.1 * attempt.axis_error;
    if (attempt.converged && (!accept || accept(attempt.q))) {
      ++result.solutions_found;
      const double distance = (robot.UnwrapNear(attempt.q, seed) - seed).norm();
      if (!result.success || distance < best_distance) {
        result.success = true;
        best_distance = distance;
        result.q = attempt.q;
        result.position_error = attempt.position_error;
        result.axis_error = attempt.axis_error;
      }
    } else if (!result.success && error < best_error) {
      best_error = error;
      result.q = attempt.q;
      result.position_error = attempt.position_error;
      result.axis_error = attempt.axis_error;
    }
  }
  std::ostringstream msg;
  if (result.success) {
    msg << result.solutions_found << " of " << params.attempts
        << " attempts converged and were accepted; closest to the seed at " << best_distance
        << " rad";
  } else {
    msg << "no accepted solution in " << params.attempts << " attempts; closest miss "
        << result.position_error << " m, " << result.axis_error << " rad";
  }
  result.message = msg.str();
  return result;
}

}  // namespace foresight::planning
