#pragma once

#include <Eigen/Core>

#include "core/motion/trajectory.h"

namespace foresight::occupancy::testing {

// A standing rest posture inside the default GridSpec (pelvis near (-0.1, -1.6, 0.75), facing +y),
// close to the authors' scene rest pose.
inline Eigen::VectorXd RestPose() {
  Eigen::VectorXd q(motion::kHumanDof);
  q << -0.1, -1.6, 0.75, 1.5708,  // pelvis x, y, z (m), yaw (rad)
      0.0, 0.0, 0.0,              // torso
      1.468, -0.236, -0.023,      // right shoulder X, Z, Y
      0.07, 0.342;                // arm stretch (m), elbow
  return q;
}

// A reach towards the table: the pelvis steps and turns, the torso leans, the arm swings out.
inline Eigen::VectorXd ReachPose() {
  Eigen::VectorXd q(motion::kHumanDof);
  q << 0.0, -1.45, 0.73, 1.9,  //
      0.25, 0.15, 0.05,        //
      0.6, 0.7, -0.6,          //
      0.12, 0.9;
  return q;
}

// cols postures evenly spaced from a to b (linear in joint space), rows = 12.
inline Eigen::MatrixXd LinearPath(const Eigen::VectorXd& a, const Eigen::VectorXd& b, int cols) {
  Eigen::MatrixXd path(a.size(), cols);
  for (int c = 0; c < cols; ++c) {
    const double s = cols > 1 ? static_cast<double>(c) / (cols - 1) : 0.0;
    path.col(c) = (1.0 - s) * a + s * b;
  }
  return path;
}

}  // namespace foresight::occupancy::testing
