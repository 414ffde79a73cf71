#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "core/planning/robot_model.h"

namespace foresight::planning {

// Damped-least-squares inverse kinematics of the chain's tip link with random restarts.
struct IkParams {
  int max_iterations = 300;          // per attempt (>= 1)
  int attempts = 32;                 // attempts; the first starts at the seed (>= 1)
  double position_tolerance = 1e-4;  // tool position error, m (> 0)
  double axis_tolerance = 0.01;      // tool x-axis direction error, rad (> 0), when requested
  double damping = 0.05;             // DLS damping (> 0)
  double max_step = 0.2;             // largest joint step per iteration, rad (> 0)
  uint64_t seed = 1;                 // std::mt19937_64 seed of the restarts
};

struct IkTarget {
  Eigen::Vector3d p_W = Eigen::Vector3d::Zero();  // wanted tip-link origin, world, m
  // Wanted world direction of the tip axis axis_T (the approach direction); none = any.
  std::optional<Eigen::Vector3d> tool_axis_W;
  // The tip frame's approach axis, in the tip frame (the PR2 gripper's is x, a flange's z).
  Eigen::Vector3d axis_T = Eigen::Vector3d::UnitX();
};

struct IkResult {
  bool success = false;
  Eigen::VectorXd q;            // best configuration found (continuous joints in (-pi, pi])
  double position_error = 0.0;  // m
  double axis_error = 0.0;      // rad (0 when no axis was requested)
  int solutions_found = 0;      // converged and accepted attempts
  std::string message;
};

// Among the attempts that converge and pass `accept` (e.g. a collision check; null = all), returns
// the one closest to `seed` in joint space; deterministic for params.seed. Throws
// std::invalid_argument for invalid params, a seed of the wrong size or non-finite target.
[[nodiscard]] IkResult SolveIk(const RobotModel& robot, const IkTarget& target,
                               const Eigen::Ref<const Eigen::VectorXd>& seed,
                               const IkParams& params = {},
                               const std::function<bool(const Eigen::VectorXd&)>& accept = {});

}  // namespace foresight::planning
