#pragma once

#include "core/planning/stomp.h"
#include "core/planning/trajectory_cost.h"

namespace foresight::planning {

// `params` with the robot's own noise per joint (RobotModel::noise_stddev) when it names none.
[[nodiscard]] inline StompParams WithRobotNoise(StompParams params, const RobotModel& robot) {
  if (params.stddev.empty()) {
    const Eigen::VectorXd& s = robot.noise_stddev();
    params.stddev.assign(s.data(), s.data() + s.size());
  }
  return params;
}

// Adapts a TrajectoryCost to STOMP: one object per thread (it owns the FK scratch). The
// TrajectoryCost must outlive it. Evaluation allocates nothing.
class RobotStompCost final : public StompCost {
 public:
  explicit RobotStompCost(const TrajectoryCost& cost) : cost_(&cost) {}

  [[nodiscard]] int num_joints() const override { return cost_->robot().dof(); }
  bool Evaluate(const Eigen::Ref<const Eigen::MatrixXd>& trajectory, double dt,
                Eigen::Ref<Eigen::VectorXd> costs) override {
    last_ = cost_->Evaluate(trajectory, dt, ws_, costs);
    return last_.valid();
  }
  // Rollouts are checked along the chords between their waypoints (SegmentCheck::kChords).
  void EvaluateRollout(const Eigen::Ref<const Eigen::MatrixXd>& trajectory, double dt,
                       Eigen::Ref<Eigen::VectorXd> costs) override {
    last_ = cost_->Evaluate(trajectory, dt, ws_, costs, SegmentCheck::kChords);
  }
  [[nodiscard]] bool IsValid(const Eigen::Ref<const Eigen::VectorXd>& q) override {
    return cost_->IsValid(q, ws_);
  }
  // The TrajectoryCost is immutable (fixed scene, fixed interference field): the same trajectory
  // always costs the same.
  [[nodiscard]] bool IsStationary() const override { return true; }
  // Breakdown of the most recent Evaluate or EvaluateRollout.
  [[nodiscard]] const CostBreakdown& last_breakdown() const { return last_; }
  [[nodiscard]] CostWorkspace& workspace() { return ws_; }

 private:
  const TrajectoryCost* cost_;
  CostWorkspace ws_;
  CostBreakdown last_;
};

}  // namespace foresight::planning
