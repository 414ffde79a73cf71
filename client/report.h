#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "core/motion/human_model.h"
#include "core/occupancy/grid_spec.h"
#include "core/planning/robot_model.h"
#include "core/planning/scene.h"

namespace foresight::client {

// World-frame (W) geometry of the robot and the person of one scene: robot forward kinematics
// (collision spheres, link origins, tool frame) and the human model's capsules placed through the
// scene's human_frame. Immutable after construction.
class SceneGeometry {
 public:
  // Throws std::invalid_argument for a scene whose robot placement is invalid.
  explicit SceneGeometry(const planning::Scene& scene, const motion::HumanModelParams& human = {});

  [[nodiscard]] const planning::Scene& scene() const { return scene_; }
  [[nodiscard]] const planning::RobotModel& robot() const { return robot_; }
  // X_WR: recording frame R (human poses, the model's grid) -> world W.
  [[nodiscard]] const Eigen::Isometry3d& X_WR() const { return X_WR_; }

  // Centres of the robot's collision spheres (3 x spheres, frame-sorted as RobotModel::spheres),
  // W, m, for joint positions q (one per robot joint). Throws std::invalid_argument for a wrong
  // size.
  [[nodiscard]] Eigen::Matrix3Xd SphereCentres(const Eigen::Ref<const Eigen::VectorXd>& q) const;
  // Origins of the chain frames in order, then the tip link (3 x (frames + 1)), W, m: the arm's
  // link polyline.
  [[nodiscard]] Eigen::Matrix3Xd FrameOrigins(const Eigen::Ref<const Eigen::VectorXd>& q) const;
  // Position of the chain's tip link (the tool), W, m.
  [[nodiscard]] Eigen::Vector3d ToolPosition(const Eigen::Ref<const Eigen::VectorXd>& q) const;
  // The person's capsules (HumanModel::Capsules order) for a 12-DoF pose in frame R, moved to W.
  // Throws std::invalid_argument for a bad pose (as HumanModel::Capsules).
  [[nodiscard]] std::vector<motion::Capsule> HumanCapsules(
      const Eigen::Ref<const Eigen::VectorXd>& pose) const;
  // Smallest clearance between any robot collision sphere at q and any human capsule at `pose`,
  // m (negative: they overlap by that much).
  [[nodiscard]] double Clearance(const Eigen::Ref<const Eigen::VectorXd>& q,
                                 const Eigen::Ref<const Eigen::VectorXd>& pose) const;

 private:
  void CheckArm(const Eigen::Ref<const Eigen::VectorXd>& q) const;

  planning::Scene scene_;
  planning::RobotModel robot_;
  motion::HumanModel human_;
  Eigen::Isometry3d X_WR_;
};

// One replanning tick as the report shows it.
struct ReportTick {
  int tick = 0;                     // server tick number (1 = first)
  double time = 0.0;                // session-clock time the tick planned from, s
  Eigen::VectorXd pose;             // latest human pose folded in, 12 DoF, frame R (empty: none)
  Eigen::VectorXd robot;            // robot joint positions at `time` (one per joint)
  Eigen::MatrixXd best_trajectory;  // best plan, rows = joints, cols = waypoints (0 cols: none)
  int best_task = -1;               // index into ReportInput::task_names; -1: no usable plan
  std::vector<double> task_costs;   // total cost per task, task order (NaN: no plan)
  std::vector<double> class_probabilities;  // posterior, model class order
  // The occupancy set held after this tick: (linear voxel index on the model grid, probability).
  std::vector<std::pair<uint32_t, float>> voxels;
  double latency = 0.0;  // client-measured latency of this tick, s
};

// Everything report.html draws.
struct ReportInput {
  std::string title;                     // heading of the page
  occupancy::GridSpec grid;              // the model's voxel grid, frame R
  std::vector<std::string> class_names;  // model class order
  std::vector<std::string> task_names;   // session task order
  std::vector<ReportTick> ticks;         // in tick order
  nlohmann::json summary;                // shown as a table (summary.json's content)
};

// Writes dir/report.html: one self-contained page (three.js and the page script inlined, the data
// embedded as JSON, nothing fetched at load) that draws the scene's obstacles, the robot's
// spheres and links, the person's capsules, the predicted occupancy voxels coloured by
// probability and the best plan's tool path at each tick (slider and play button), and a chart
// of every task's cost per tick. The page sets data-voxels, data-spheres, data-capsules and
// data-painted (non-background pixels of the canvas) on <body> after its first render, and
// data-error when rendering failed. Creates dir if needed. Throws std::runtime_error when the
// file cannot be written, std::invalid_argument for a tick whose sizes do not match the input
// (robot joints, task costs, voxel index outside the grid).
void WriteReport(const ReportInput& input, const SceneGeometry& geometry, const std::string& dir);

// The version of three.js the page embeds ("" when the build had none; the page then shows an
// error instead of the 3-D view).
[[nodiscard]] const char* EmbeddedThreeVersion();

}  // namespace foresight::client
