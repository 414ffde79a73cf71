// Computes the task goal configurations of a scene file: for every cylinder obstacle whose name
// starts with "cup", the robot's tip link is placed on the cup's axis `height` metres above its rim
// (position-only inverse kinematics, any approach direction), keeping the collision-free
// solution (every sphere clear of the static obstacles by the default cost clearance) that is
// closest to the scene's start configuration. Prints the "goals" array to paste into the file.
//
// Usage: planning_scene_goals <scene.json> [height_m = 0.06]
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <memory>
#include <string>

#include "core/planning/inverse_kinematics.h"
#include "core/planning/scene.h"
#include "core/planning/trajectory_cost.h"

namespace {

using foresight::planning::CostParams;
using foresight::planning::CostWorkspace;
using foresight::planning::IkParams;
using foresight::planning::IkTarget;
using foresight::planning::ShapeType;

int Run(int argc, char** argv) {
  if (argc < 2 || argc > 3) {
    std::fprintf(stderr, "usage: %s <scene.json> [height_above_rim_m = 0.06]\n", argv[0]);
    return 2;
  }
  const double height = argc == 3 ? std::atof(argv[2]) : 0.06;
  const foresight::planning::Scene scene = foresight::planning::LoadScene(argv[1]);
  auto robot = std::make_shared<const foresight::planning::RobotModel>(
      foresight::planning::MakeRobotModel(scene));
  auto sdf = std::make_shared<const foresight::planning::SignedDistanceField>(
      foresight::planning::BuildSceneDistanceField(scene, *robot));
  // Goals must be free of obstacle cost: no sphere within the default clearance of an obstacle.
  CostParams obstacle_only;
  obstacle_only.smoothness_weight = 0.0;
  obstacle_only.interference_weight = 0.0;
  obstacle_only.length_weight = 0.0;
  const foresight::planning::TrajectoryCost cost(robot, sdf, obstacle_only);
  CostWorkspace ws;
  const auto accept = [&](const Eigen::VectorXd& q) {
    bool collides = false;
    return cost.StateCost(q, ws, &collides, nullptr) == 0.0 && !collides;
  };

  {
    bool collides = false;
    const double start_cost = cost.StateCost(scene.start, ws, &collides, nullptr);
    std::fprintf(stderr, "start: %s, obstacle cost %g\n",
                 collides ? "COLLIDES with a static obstacle" : "collision-free", start_cost);
  }
  std::printf("\"goals\": [\n");
  bool first = true;
  int failures = 0;
  for (const foresight::planning::Primitive& p : scene.obstacles) {
    if (p.type != ShapeType::kCylinder || p.name.rfind("cup", 0) != 0) continue;
    IkTarget target;
    target.p_W = p.X_WS * Eigen::Vector3d(0.0, 0.0, 0.5 * p.length + height);
    const foresight::planning::IkResult ik =
        foresight::planning::SolveIk(*robot, target, scene.start, IkParams{}, accept);
    std::fprintf(stderr, "%s: %s\n", p.name.c_str(), ik.message.c_str());
    if (!ik.success) {
      ++failures;
      continue;
    }
    std::printf("%s  {\"name\": \"%s\", \"tool_position\": [%.4f, %.4f, %.4f],\n",
                first ? "" : ",\n", p.name.c_str(), target.p_W.x(), target.p_W.y(), target.p_W.z());
    std::printf("   \"configuration\": [");
    for (int j = 0; j < ik.q.size(); ++j) std::printf("%s%.6f", j ? ", " : "", ik.q[j]);
    std::printf("]}");
    first = false;
  }
  std::printf("\n]\n");
  return failures == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return Run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
