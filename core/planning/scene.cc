#include "core/planning/scene.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "core/common/confined_path.h"
#include "core/common/demand.h"
#include "core/common/strict_json.h"

namespace foresight::planning {
namespace {

using nlohmann::json;

constexpr const char* kFormat = "foresight-scene";
constexpr int kVersion = 2;
constexpr double kGoalPositionTolerance = 0.01;  // m

[[noreturn]] void Fail(const std::string& source, const std::string& pointer,
                       const std::string& what) {
  throw std::invalid_argument(source + ": " + (pointer.empty() ? std::string("/") : pointer) +
                              ": " + what);
}

std::string EscapePointer(const std::string& key) {
  std::string out;
  for (char c : key) {
    if (c == '~') {
      out += "~0";
    } else if (c == '/') {
      out += "~1";
    } else {
      out += c;
    }
  }
  return out;
}

std::string TypeName(const json& j) { return j.type_name(); }

// Every number of a scene is a length (m) or an angle (rad); none has a use beyond this, and
// bounding them keeps squared distances, float samples and node counts exact.
constexpr double kMaxMagnitude = 1e4;

double AsNumber(const json& j, const std::string& source, const std::string& pointer) {
  if (!j.is_number()) Fail(source, pointer, "expected a number, got " + TypeName(j));
  const double v = j.get<double>();
  if (!std::isfinite(v)) Fail(source, pointer, "number is not finite");
  if (std::abs(v) > kMaxMagnitude) {
    std::ostringstream msg;
    msg << v << " is beyond +-" << kMaxMagnitude << " (m or rad)";
    Fail(source, pointer, msg.str());
  }
  return v;
}

// A JSON object with a fixed set of allowed keys; unknown keys are rejected up front.
class ObjectReader {
 public:
  ObjectReader(const json& j, std::string pointer, const std::string& source,
               const std::vector<const char*>& allowed)
      : j_(j), pointer_(std::move(pointer)), source_(source) {
    if (!j.is_object()) Fail(source_, pointer_, "expected an object, got " + TypeName(j));
    for (const char* key : allowed) allowed_.insert(key);
    for (const auto& item : j.items()) {
      if (allowed_.count(item.key()) == 0) {
        std::string list;
        for (const std::string& a : allowed_) list += (list.empty() ? "" : ", ") + a;
        Fail(source_, Pointer(item.key()),
             "unknown key '" + item.key() + "' (allowed: " + list + ")");
      }
    }
  }

  [[nodiscard]] std::string Pointer(const std::string& key) const {
    return pointer_ + "/" + EscapePointer(key);
  }
  [[nodiscard]] const std::string& pointer() const { return pointer_; }
  [[nodiscard]] bool Has(const std::string& key) const {
    FORESIGHT_DEMAND(allowed_.count(key) == 1);
    return j_.contains(key);
  }
  [[nodiscard]] const json& Required(const std::string& key) const {
    FORESIGHT_DEMAND(allowed_.count(key) == 1);
    const auto it = j_.find(key);
    if (it == j_.end()) Fail(source_, pointer_, "missing required field '" + key + "'");
    return *it;
  }
  [[nodiscard]] double Number(const std::string& key) const {
    return AsNumber(Required(key), source_, Pointer(key));
  }
  [[nodiscard]] double PositiveNumber(const std::string& key) const {
    const double v = Number(key);
    if (!(v > 0.0)) {
      std::ostringstream msg;
      msg << "must be positive, got " << v;
      Fail(source_, Pointer(key), msg.str());
    }
    return v;
  }
  [[nodiscard]] std::string String(const std::string& key) const {
    const json& v = Required(key);
    if (!v.is_string()) Fail(source_, Pointer(key), "expected a string, got " + TypeName(v));
    return v.get<std::string>();
  }
  [[nodiscard]] Eigen::VectorXd Vector(const std::string& key, int size) const {
    const json& v = Required(key);
    const std::string p = Pointer(key);
    if (!v.is_array()) Fail(source_, p, "expected an array, got " + TypeName(v));
    if (static_cast<int>(v.size()) != size) {
      std::ostringstream msg;
      msg << "expected " << size << " numbers, got " << v.size();
      Fail(source_, p, msg.str());
    }
    Eigen::VectorXd out(size);
    for (int i = 0; i < size; ++i) out[i] = AsNumber(v[i], source_, p + "/" + std::to_string(i));
    return out;
  }
  [[nodiscard]] Eigen::Vector3d Vec3(const std::string& key) const { return Vector(key, 3); }
  [[nodiscard]] const std::string& source() const { return source_; }

 private:
  const json& j_;
  std::string pointer_;
  const std::string& source_;
  std::set<std::string> allowed_;
};

YawPose ReadYawPose(const ObjectReader& parent, const std::string& key) {
  const ObjectReader r(parent.Required(key), parent.Pointer(key), parent.source(),
                       {"x", "y", "z", "yaw"});
  YawPose p;
  p.x = r.Number("x");
  p.y = r.Number("y");
  p.z = r.Number("z");
  p.yaw = r.Number("yaw");
  return p;
}

Eigen::Matrix3d RotationFromRpy(const Eigen::Vector3d& rpy) {
  return (Eigen::AngleAxisd(rpy.z(), Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(rpy.y(), Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rpy.x(), Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

Eigen::VectorXd ReadJointVector(const ObjectReader& r, const std::string& key,
                                const RobotModel& robot) {
  Eigen::VectorXd q = r.Vector(key, robot.dof());
  for (int j = 0; j < robot.dof(); ++j) {
    if (q[j] < robot.lower_limits()[j] || q[j] > robot.upper_limits()[j]) {
      std::ostringstream msg;
      msg << q[j] << " outside the limits [" << robot.lower_limits()[j] << ", "
          << robot.upper_limits()[j] << "] of " << robot.joint_names()[static_cast<size_t>(j)];
      Fail(r.source(), r.Pointer(key) + "/" + std::to_string(j), msg.str());
    }
  }
  return q;
}

// The scene's robot: URDF and description (files in the robot search path, or inline), chain,
// held joints and mounting; loaded.
SceneRobot ReadRobot(const ObjectReader& robot, const std::string& source,
                     const RobotLoadOptions& options) {
  SceneRobot out;
  RobotSource src;
  if (robot.Has("urdf") == robot.Has("urdf_xml")) {
    Fail(source, "/robot",
         "give one of 'urdf' (a package:// name or a path in the robot search "
         "path) and 'urdf_xml' (the URDF itself)");
  }
  const auto read_file = [&](const std::string& key, const std::string& what, int64_t cap,
                             std::string* text) {
    const std::string name = robot.String(key);
    RobotFile file;
    try {
      file = ResolveRobotFile(name, options.search_path, "", what);
    } catch (const std::invalid_argument& e) {
      Fail(source, robot.Pointer(key), e.what());
    }
    std::error_code ec;
    const uintmax_t bytes = std::filesystem::file_size(file.path, ec);
    if (ec) Fail(source, robot.Pointer(key), what + " '" + file.display + "' cannot be read");
    if (bytes > static_cast<uintmax_t>(cap)) {
      Fail(source, robot.Pointer(key),
           what + " '" + file.display + "' has " + std::to_string(bytes) +
               " bytes, over the size cap of " + std::to_string(cap));
    }
    std::ifstream in(file.path, std::ios::binary);
    std::ostringstream content;
    content << in.rdbuf();
    *text = content.str();
    return file;
  };
  if (robot.Has("urdf")) {
    out.urdf = robot.String("urdf");
    src.urdf_file = read_file("urdf", "URDF", options.params.max_urdf_bytes, &src.urdf_text);
  } else {
    out.urdf = "inline";
    src.urdf_text = robot.String("urdf_xml");
  }
  if (robot.Has("description")) {
    const json& d = robot.Required("description");
    if (d.is_string()) {
      out.description = d.get<std::string>();
      const RobotFile file = read_file("description", "robot description",
                                       options.params.max_description_bytes, &src.description_text);
      src.description_name = file.display;
    } else if (d.is_object()) {
      out.description = "inline";
      src.description_text = d.dump();
      src.description_name = source + ": /robot/description";
    } else {
      Fail(source, "/robot/description", "expected a file name or an object, got " + TypeName(d));
    }
  }
  out.base_link = robot.String("base_link");
  out.tip_link = robot.String("tip_link");
  src.base_link = out.base_link;
  src.tip_link = out.tip_link;
  if (robot.Has("joint_positions")) {
    const json& held = robot.Required("joint_positions");
    if (!held.is_object()) {
      Fail(source, "/robot/joint_positions", "expected an object of joint names to positions");
    }
    for (const auto& item : held.items()) {
      out.joint_positions[item.key()] =
          AsNumber(item.value(), source, "/robot/joint_positions/" + EscapePointer(item.key()));
    }
  }
  src.held_joints = out.joint_positions;
  if (robot.Has("mount")) {
    const ObjectReader m(robot.Required("mount"), "/robot/mount", source, {"position", "rpy"});
    out.X_WB.translation() = m.Vec3("position");
    if (m.Has("rpy")) out.X_WB.linear() = RotationFromRpy(m.Vec3("rpy"));
  }
  try {
    out.model = std::make_shared<const RobotDescription>(
        LoadRobotDescription(src, options.search_path, options.params));
  } catch (const std::invalid_argument& e) {
    Fail(source, "/robot", e.what());
  }
  return out;
}

}  // namespace

Eigen::Isometry3d YawPose::ToIsometry() const {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  X.translation() = Eigen::Vector3d(x, y, z);
  return X;
}

int Scene::GoalIndex(const std::string& goal_name) const {
  std::string known;
  for (size_t i = 0; i < goals.size(); ++i) {
    if (goals[i].name == goal_name) return static_cast<int>(i);
    known += (known.empty() ? "" : ", ") + goals[i].name;
  }
  throw std::invalid_argument("scene '" + name + "' has no goal '" + goal_name +
                              "' (goals: " + known + ")");
}

Scene ParseScene(const std::string& json_text, const std::string& source,
                 const std::string& base_dir, const RobotLoadOptions& robots,
                 const std::string& base_label) {
  const json root = ParseStrictJson(json_text, source);
  const ObjectReader top(root, "", source,
                         {"format", "version", "name", "description", "provenance", "workspace",
                          "distance_field", "obstacles", "human", "robot"});
  Scene scene;
  if (top.String("format") != kFormat) {
    Fail(source, "/format",
         "expected \"" + std::string(kFormat) + "\", got \"" + top.String("format") + "\"");
  }
  {
    const json& v = top.Required("version");
    if (v.is_number_integer() && v.get<int64_t>() == 1) {
      Fail(source, "/version",
           "version 1 scenes name a compiled-in robot ('robot.model'); this build reads version 2, "
           "whose robot section names a URDF, its base and tip links and its mounting "
           "(scenes/README.md)");
    }
    if (!v.is_number_integer() || v.get<int64_t>() != kVersion) {
      Fail(source, "/version",
           "unsupported version " + v.dump() + " (this build reads " + std::to_string(kVersion) +
               ")");
    }
  }
  scene.name = top.String("name");
  if (scene.name.empty()) Fail(source, "/name", "must not be empty");
  if (top.Has("description")) scene.description = top.String("description");
  if (top.Has("provenance")) static_cast<void>(top.String("provenance"));

  {
    const ObjectReader w(top.Required("workspace"), "/workspace", source, {"min", "max"});
    const Eigen::Vector3d lo = w.Vec3("min");
    const Eigen::Vector3d hi = w.Vec3("max");
    if (!(lo.array() < hi.array()).all()) {
      std::ostringstream msg;
      msg << "max [" << hi.transpose() << "] must exceed min [" << lo.transpose()
          << "] on every axis";
      Fail(source, "/workspace/max", msg.str());
    }
    scene.workspace = Eigen::AlignedBox3d(lo, hi);
  }

  if (top.Has("distance_field")) {
    const ObjectReader d(top.Required("distance_field"), "/distance_field", source,
                         {"resolution", "max_distance", "min", "max"});
    if (d.Has("resolution")) {
      scene.distance_field.resolution = d.Number("resolution");
      if (!(scene.distance_field.resolution >= DistanceFieldParams::kMinResolution &&
            scene.distance_field.resolution <= DistanceFieldParams::kMaxResolution)) {
        std::ostringstream msg;
        msg << "must be in [" << DistanceFieldParams::kMinResolution << ", "
            << DistanceFieldParams::kMaxResolution << "] m, got "
            << scene.distance_field.resolution;
        Fail(source, "/distance_field/resolution", msg.str());
      }
    }
    if (d.Has("max_distance")) {
      scene.distance_field.max_distance = d.PositiveNumber("max_distance");
      if (scene.distance_field.max_distance > DistanceFieldParams::kMaxMaxDistance) {
        std::ostringstream msg;
        msg << "must be at most " << DistanceFieldParams::kMaxMaxDistance << " m, got "
            << scene.distance_field.max_distance;
        Fail(source, "/distance_field/max_distance", msg.str());
      }
    }
    if (d.Has("min") != d.Has("max")) {
      Fail(source, "/distance_field", "give both 'min' and 'max' or neither");
    }
    if (d.Has("min")) {
      const Eigen::Vector3d lo = d.Vec3("min");
      const Eigen::Vector3d hi = d.Vec3("max");
      if (!(lo.array() < hi.array()).all()) {
        Fail(source, "/distance_field/max", "must exceed 'min' on every axis");
      }
      scene.distance_field_bounds = Eigen::AlignedBox3d(lo, hi);
    }
  }

  // The robot comes before the obstacles: robot-frame obstacles need its mounting.
  const ObjectReader robot(top.Required("robot"), "/robot", source,
                           {"urdf", "urdf_xml", "description", "base_link", "tip_link", "mount",
                            "joint_positions", "start", "goals"});
  scene.robot = ReadRobot(robot, source, robots);
  std::optional<RobotModel> model;
  try {
    model.emplace(scene.robot.model, scene.robot.X_WB);
  } catch (const std::invalid_argument& e) {
    Fail(source, "/robot/mount", e.what());
  }
  scene.start = ReadJointVector(robot, "start", *model);
  {
    const json& goals = robot.Required("goals");
    if (!goals.is_array())
      Fail(source, "/robot/goals", "expected an array, got " + TypeName(goals));
    std::set<std::string> names;
    for (size_t i = 0; i < goals.size(); ++i) {
      const std::string p = "/robot/goals/" + std::to_string(i);
      const ObjectReader g(goals[i], p, source, {"name", "configuration", "tool_position"});
      TaskGoal goal;
      goal.name = g.String("name");
      if (goal.name.empty()) Fail(source, g.Pointer("name"), "must not be empty");
      if (!names.insert(goal.name).second) {
        Fail(source, g.Pointer("name"), "duplicate goal name '" + goal.name + "'");
      }
      goal.configuration = ReadJointVector(g, "configuration", *model);
      if (g.Has("tool_position")) {
        goal.tool_position_W = g.Vec3("tool_position");
        const Eigen::Vector3d reached = model->TipPose(goal.configuration).translation();
        const double error = (reached - *goal.tool_position_W).norm();
        if (error > kGoalPositionTolerance) {
          std::ostringstream msg;
          msg << "configuration puts the tip link at [" << reached.transpose() << "], " << error
              << " m from this tool_position (tolerance " << kGoalPositionTolerance
              << " m); recompute the goal (scenes/README.md)";
          Fail(source, g.Pointer("tool_position"), msg.str());
        }
      }
      scene.goals.push_back(std::move(goal));
    }
  }

  {
    const ObjectReader h(top.Required("human"), "/human", source, {"pelvis", "human_frame"});
    scene.human_pelvis = ReadYawPose(h, "pelvis");
    scene.human_frame = ReadYawPose(h, "human_frame");
  }

  const json& obstacles = top.Required("obstacles");
  if (!obstacles.is_array()) {
    Fail(source, "/obstacles", "expected an array, got " + TypeName(obstacles));
  }
  std::set<std::string> obstacle_names;
  for (size_t i = 0; i < obstacles.size(); ++i) {
    const std::string p = "/obstacles/" + std::to_string(i);
    const json& o = obstacles[i];
    if (!o.is_object()) Fail(source, p, "expected an object, got " + TypeName(o));
    if (!o.contains("type") || !o["type"].is_string()) {
      Fail(source, p, "missing required string field 'type' (box, cylinder, sphere, octree)");
    }
    const std::string type = o["type"].get<std::string>();
    std::vector<const char*> keys;
    if (type == "box") {
      keys = {"name", "type", "frame", "position", "rpy", "size"};
    } else if (type == "cylinder") {
      keys = {"name", "type", "frame", "position", "rpy", "radius", "length"};
    } else if (type == "sphere") {
      keys = {"name", "type", "frame", "position", "radius"};
    } else if (type == "octree") {
      keys = {"name", "type", "frame", "position", "rpy", "file"};
    } else {
      Fail(source, p + "/type",
           "unknown obstacle type \"" + type + "\" (known: box, cylinder, sphere, octree)");
    }
    const ObjectReader r(o, p, source, keys);
    const std::string name = r.String("name");
    if (name.empty()) Fail(source, r.Pointer("name"), "must not be empty");
    if (!obstacle_names.insert(name).second) {
      Fail(source, r.Pointer("name"), "duplicate obstacle name '" + name + "'");
    }
    std::string frame = "world";
    if (r.Has("frame")) frame = r.String("frame");
    Eigen::Isometry3d X_WF = Eigen::Isometry3d::Identity();
    if (frame == "robot_base") {
      X_WF = model->X_WB();
    } else if (frame != "world") {
      // A link of the robot that does not move with the chain (its base, a torso held still).
      const LinkFrame* link = scene.robot.model->FindLink(frame);
      if (link == nullptr || link->frame != 0) {
        Fail(source, r.Pointer("frame"),
             "unknown frame \"" + frame +
                 "\" (known: world, robot_base, or a robot link fixed to the base such as '" +
                 scene.robot.model->base_link + "')");
      }
      X_WF = model->X_WB() * link->X_FL;
    }
    Eigen::Isometry3d X_FS = Eigen::Isometry3d::Identity();
    X_FS.translation() = r.Vec3("position");
    // Spheres take no "rpy" (ObjectReader refused it above): they have no orientation.
    if (type != "sphere" && r.Has("rpy")) X_FS.linear() = RotationFromRpy(r.Vec3("rpy"));
    const Eigen::Isometry3d X_WS = X_WF * X_FS;

    if (type == "octree") {
      OctreeSource tree;
      tree.name = name;
      tree.file = r.String("file");
      // Scene files may only name files inside their own directory.
      try {
        std::vector<std::filesystem::path> roots;
        if (!base_dir.empty()) roots.emplace_back(base_dir);
        tree.path =
            common::ResolveConfined(tree.file, roots, "octree file", base_label).path.string();
      } catch (const std::invalid_argument& e) {
        Fail(source, r.Pointer("file"), e.what());
      }
      tree.X_WO = X_WS;
      scene.octrees.push_back(std::move(tree));
      continue;
    }
    Primitive prim;
    prim.name = name;
    prim.X_WS = X_WS;
    if (type == "box") {
      prim.type = ShapeType::kBox;
      prim.size = r.Vec3("size");
      for (int a = 0; a < 3; ++a) {
        if (!(prim.size[a] > 0.0)) {
          std::ostringstream msg;
          msg << "must be positive, got " << prim.size[a];
          Fail(source, r.Pointer("size") + "/" + std::to_string(a), msg.str());
        }
      }
    } else if (type == "cylinder") {
      prim.type = ShapeType::kCylinder;
      prim.radius = r.PositiveNumber("radius");
      prim.length = r.PositiveNumber("length");
    } else {
      prim.type = ShapeType::kSphere;
      prim.radius = r.PositiveNumber("radius");
    }
    scene.obstacles.push_back(std::move(prim));
  }
  return scene;
}

Scene LoadScene(const std::string& path, const RobotLoadOptions& robots,
                const std::string& source) {
  const std::string name = source.empty() ? path : source;
  std::error_code ec;
  const uintmax_t bytes = std::filesystem::file_size(path, ec);
  if (ec) throw std::invalid_argument(name + ": cannot open scene file");
  if (bytes > kMaxSceneFileBytes) {
    throw std::invalid_argument(name + ": " + std::to_string(bytes) +
                                " bytes, more than a scene file's limit of " +
                                std::to_string(kMaxSceneFileBytes));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(name + ": cannot open scene file");
  std::ostringstream text;
  text << in.rdbuf();
  const std::filesystem::path p(path);
  Scene scene = ParseScene(
      text.str(), name, p.has_parent_path() ? p.parent_path().string() : std::string("."), robots);
  scene.path = path;
  return scene;
}

RobotModel MakeRobotModel(const Scene& scene) {
  return RobotModel(scene.robot.model, scene.robot.X_WB);
}

SignedDistanceField BuildSceneDistanceField(const Scene& scene, const RobotModel& robot,
                                            const std::atomic<bool>* cancel) {
  Eigen::AlignedBox3d bounds;
  if (scene.distance_field_bounds) {
    bounds = *scene.distance_field_bounds;
  } else {
    bounds = robot.ReachBoxW().intersection(scene.workspace);
    if (bounds.isEmpty()) {
      throw std::invalid_argument("scene '" + scene.name +
                                  "': the robot's reach box does not meet the workspace");
    }
  }
  return BuildSignedDistanceField(scene.obstacles, scene.octrees, bounds, scene.distance_field,
                                  cancel);
}

}  // namespace foresight::planning
