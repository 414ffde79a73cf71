#include "client/report.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "client/output.h"
#include "client/web/report_assets.h"

namespace foresight::client {
namespace {

// Positions are written with 0.1 mm resolution: enough for a drawing, a third of the size.
double Round(double v, double scale = 1e4) { return std::round(v * scale) / scale; }

nlohmann::json Flat(const Eigen::Ref<const Eigen::Matrix3Xd>& points) {
  nlohmann::json out = nlohmann::json::array();
  for (Eigen::Index c = 0; c < points.cols(); ++c) {
    for (int r = 0; r < 3; ++r) out.push_back(Round(points(r, c)));
  }
  return out;
}

nlohmann::json Vec3(const Eigen::Vector3d& v) { return {Round(v.x()), Round(v.y()), Round(v.z())}; }

// Column-major 4x4, the layout of three.js Matrix4.fromArray.
nlohmann::json Matrix(const Eigen::Isometry3d& X) {
  nlohmann::json out = nlohmann::json::array();
  for (int c = 0; c < 4; ++c) {
    for (int r = 0; r < 4; ++r) out.push_back(Round(X.matrix()(r, c), 1e9));
  }
  return out;
}

// Distance from point p to the segment [a, b].
double SegmentDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                       const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double s = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  const Eigen::Vector3d closest = a + s * ab;
  return (p - closest).norm();
}

nlohmann::json SceneJson(const planning::Scene& scene) {
  nlohmann::json obstacles = nlohmann::json::array();
  for (const planning::Primitive& p : scene.obstacles) {
    nlohmann::json o = {
        {"name", p.name}, {"type", planning::ToString(p.type)}, {"matrix", Matrix(p.X_WS)}};
    switch (p.type) {
      case planning::ShapeType::kBox:
        o["size"] = Vec3(p.size);
        break;
      case planning::ShapeType::kCylinder:
        o["radius"] = p.radius;
        o["length"] = p.length;
        break;
      case planning::ShapeType::kSphere:
        o["radius"] = p.radius;
        break;
    }
    obstacles.push_back(std::move(o));
  }
  return {
      {"name", scene.name},
      {"obstacles", std::move(obstacles)},
      {"workspace", {{"min", Vec3(scene.workspace.min())}, {"max", Vec3(scene.workspace.max())}}}};
}

nlohmann::json TickJson(const ReportTick& t, const ReportInput& input, const SceneGeometry& g) {
  const std::string where = "report tick " + std::to_string(t.tick) + ": ";
  nlohmann::json j = {{"tick", t.tick},
                      {"time", Round(t.time, 1e6)},
                      {"latency_ms", Round(t.latency * 1e3, 1e3)},
                      {"best", t.best_task}};
  j["spheres"] = Flat(g.SphereCentres(t.robot));
  j["links"] = Flat(g.FrameOrigins(t.robot));
  nlohmann::json tool = nlohmann::json::array();
  if (t.best_trajectory.cols() > 0) {
    if (t.best_trajectory.rows() != g.robot().dof()) {
      throw std::invalid_argument(where + "best trajectory has " +
                                  std::to_string(t.best_trajectory.rows()) + " joints, expected " +
                                  std::to_string(g.robot().dof()));
    }
    Eigen::Matrix3Xd path(3, t.best_trajectory.cols());
    for (Eigen::Index c = 0; c < t.best_trajectory.cols(); ++c) {
      path.col(c) = g.ToolPosition(t.best_trajectory.col(c));
    }
    tool = Flat(path);
  }
  j["tool_path"] = std::move(tool);
  nlohmann::json capsules = nlohmann::json::array();
  if (t.pose.size() > 0) {
    for (const motion::Capsule& c : g.HumanCapsules(t.pose)) {
      capsules.push_back({Round(c.a.x()), Round(c.a.y()), Round(c.a.z()), Round(c.b.x()),
                          Round(c.b.y()), Round(c.b.z()), Round(c.radius)});
    }
  }
  j["capsules"] = std::move(capsules);
  if (t.task_costs.size() != input.task_names.size()) {
    throw std::invalid_argument(where + std::to_string(t.task_costs.size()) + " task costs for " +
                                std::to_string(input.task_names.size()) + " tasks");
  }
  nlohmann::json costs = nlohmann::json::array();
  for (double c : t.task_costs) {
    costs.push_back(std::isfinite(c) ? nlohmann::json(Round(c, 1e6)) : nlohmann::json());
  }
  j["costs"] = std::move(costs);
  nlohmann::json probs = nlohmann::json::array();
  for (double p : t.class_probabilities) probs.push_back(Round(p, 1e5));
  j["probs"] = std::move(probs);
  nlohmann::json idx = nlohmann::json::array();
  nlohmann::json p = nlohmann::json::array();
  const int64_t size = input.grid.size();
  for (const auto& [index, probability] : t.voxels) {
    if (static_cast<int64_t>(index) >= size) {
      throw std::invalid_argument(where + "voxel index " + std::to_string(index) +
                                  " outside the grid of " + std::to_string(size) + " voxels");
    }
    idx.push_back(index);
    p.push_back(Round(probability, 1e3));
  }
  j["voxels"] = std::move(idx);
  j["p"] = std::move(p);
  return j;
}

// Replaces the first `marker` in `text` by `value` (the marker must be there: the template is
// ours).
void Fill(std::string* text, const std::string& marker, const std::string& value) {
  const size_t at = text->find(marker);
  if (at == std::string::npos) throw std::logic_error("report template lacks " + marker);
  text->replace(at, marker.size(), value);
}

// JSON safe inside a <script> element: "</" cannot end it early.
std::string ScriptSafe(const std::string& json) {
  std::string out;
  out.reserve(json.size());
  for (size_t i = 0; i < json.size(); ++i) {
    out += json[i];
    if (json[i] == '<' && i + 1 < json.size() && json[i + 1] == '/') out += "\\";
  }
  return out;
}

}  // namespace

SceneGeometry::SceneGeometry(const planning::Scene& scene, const motion::HumanModelParams& human)
    : scene_(scene),
      robot_(planning::MakeRobotModel(scene)),
      human_(human),
      X_WR_(scene.human_frame.ToIsometry()) {}

void SceneGeometry::CheckArm(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  if (q.size() != robot_.dof()) {
    throw std::invalid_argument("robot configuration has " + std::to_string(q.size()) +
                                " joints, expected " + std::to_string(robot_.dof()));
  }
}

Eigen::Matrix3Xd SceneGeometry::SphereCentres(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  CheckArm(q);
  planning::FkWorkspace ws;
  robot_.ForwardKinematics(q, ws);
  Eigen::Matrix3Xd centres(3, static_cast<Eigen::Index>(robot_.spheres().size()));
  robot_.SphereCentresW(ws, centres);
  return centres;
}

Eigen::Matrix3Xd SceneGeometry::FrameOrigins(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  CheckArm(q);
  planning::FkWorkspace ws;
  robot_.ForwardKinematics(q, ws);
  Eigen::Matrix3Xd origins(3, robot_.num_frames() + 1);
  for (int f = 0; f < robot_.num_frames(); ++f) origins.col(f) = ws.p_WF[f];
  origins.col(robot_.num_frames()) = robot_.TipPose(ws).translation();
  return origins;
}

Eigen::Vector3d SceneGeometry::ToolPosition(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  CheckArm(q);
  planning::FkWorkspace ws;
  robot_.ForwardKinematics(q, ws);
  return robot_.TipPose(ws).translation();
}

std::vector<motion::Capsule> SceneGeometry::HumanCapsules(
    const Eigen::Ref<const Eigen::VectorXd>& pose) const {
  std::vector<motion::Capsule> capsules = human_.Capsules(pose);
  for (motion::Capsule& c : capsules) {
    c.a = X_WR_ * c.a;
    c.b = X_WR_ * c.b;
  }
  return capsules;
}

double SceneGeometry::Clearance(const Eigen::Ref<const Eigen::VectorXd>& q,
                                const Eigen::Ref<const Eigen::VectorXd>& pose) const {
  const Eigen::Matrix3Xd centres = SphereCentres(q);
  const std::vector<motion::Capsule> capsules = HumanCapsules(pose);
  double best = std::numeric_limits<double>::infinity();
  for (Eigen::Index s = 0; s < centres.cols(); ++s) {
    const double r = robot_.spheres()[static_cast<size_t>(s)].radius;
    for (const motion::Capsule& c : capsules) {
      best = std::min(best, SegmentDistance(centres.col(s), c.a, c.b) - r - c.radius);
    }
  }
  return best;
}

void WriteReport(const ReportInput& input, const SceneGeometry& geometry, const std::string& dir) {
  nlohmann::json data;
  data["title"] = input.title;
  data["summary"] = input.summary;
  data["scene"] = SceneJson(geometry.scene());
  const occupancy::GridSpec& g = input.grid;
  data["grid"] = {{"origin", Vec3(g.origin)},
                  {"dims", {g.dims.x(), g.dims.y(), g.dims.z()}},
                  {"voxel_size", g.voxel_size},
                  {"X_WR", Matrix(geometry.X_WR())}};
  data["classes"] = input.class_names;
  data["tasks"] = input.task_names;
  nlohmann::json radii = nlohmann::json::array();
  for (const planning::CollisionSphere& s : geometry.robot().spheres())
    radii.push_back(Round(s.radius));
  data["sphere_radii"] = std::move(radii);
  nlohmann::json ticks = nlohmann::json::array();
  for (const ReportTick& t : input.ticks) ticks.push_back(TickJson(t, input, geometry));
  data["ticks"] = std::move(ticks);

  std::string page = web::kReportHtml;
  Fill(&page, "/*@FORESIGHT_THREE@*/", web::kThreeJs);
  Fill(&page, "/*@FORESIGHT_DATA@*/", ScriptSafe(data.dump()));
  Fill(&page, "/*@FORESIGHT_APP@*/", web::kReportJs);

  MakeOutputDirectory(dir);
  WriteOutputFile((std::filesystem::path(dir) / "report.html").string(),
                  [&](std::ostream& out) { out << page; });
}

const char* EmbeddedThreeVersion() { return web::kThreeVersion; }

}  // namespace foresight::client
