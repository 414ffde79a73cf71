#include "core/planning/robot_description.h"

#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <console_bridge/console.h>
#include <tinyxml.h>
#include <urdf_parser/urdf_parser.h>

#include <algorithm>
#include <assimp/IOStream.hpp>
#include <assimp/IOSystem.hpp>
#include <assimp/Importer.hpp>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <limits>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "core/common/confined_path.h"

namespace foresight::planning {
namespace {

using nlohmann::json;

constexpr double kInf = std::numeric_limits<double>::infinity();
// Largest length (m) or angle (rad) a robot file may state; no robot needs more, and bounding
// the numbers keeps every product of them finite.
constexpr double kMaxMagnitude = 1e3;
// Largest velocity or acceleration limit accepted (rad/s, rad/s^2, m/s, m/s^2).
constexpr double kMaxRate = 1e4;
constexpr const char* kDescriptionFormat = "foresight-robot";
constexpr int kDescriptionVersion = 1;

[[noreturn]] void Fail(const std::string& file, const std::string& what) {
  throw std::invalid_argument(file + ": " + what);
}

std::string Num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// urdfdom reports through console_bridge, a process-wide logger: collect its messages while one
// parse runs (one at a time) so that they reach the caller's error instead of stderr.
class CapturedLog final : public console_bridge::OutputHandler {
 public:
  void log(const std::string& text, console_bridge::LogLevel level, const char* /*filename*/,
           int /*line*/) override {
    if (level < console_bridge::CONSOLE_BRIDGE_LOG_WARN) return;
    if (!text_.empty()) text_ += "; ";
    text_ += text;
  }
  [[nodiscard]] const std::string& text() const { return text_; }

 private:
  std::string text_;
};

std::mutex& ParseMutex() {
  static std::mutex m;
  return m;
}

urdf::ModelInterfaceSharedPtr ParseUrdf(const std::string& text, const std::string& name) {
  const std::lock_guard<std::mutex> lock(ParseMutex());
  CapturedLog log;
  console_bridge::useOutputHandler(&log);
  urdf::ModelInterfaceSharedPtr model;
  std::string error;
  try {
    model = urdf::parseURDF(text);
  } catch (const std::exception& e) {
    error = e.what();
  }
  console_bridge::restorePreviousOutputHandler();
  if (!model) {
    std::string why = error.empty() ? log.text() : error;
    if (why.empty()) why = "not a valid URDF";
    Fail(name, "cannot parse the URDF: " + why);
  }
  return model;
}

// What urdfdom cannot be given as it is: it refuses a revolute or prismatic joint without a
// <limit> (real files have them: the PR2's planar base) and a joint attached to an undeclared
// "world" link (Drake's files), and it drops vendor attributes.
struct UrdfPrepared {
  std::string text;                                   // for urdfdom
  std::map<std::string, double> vendor_acceleration;  // <limit drake:acceleration="...">
  std::set<std::string> unlimited;                    // revolute/prismatic joints without <limit>
};

UrdfPrepared PrepareUrdf(const std::string& text, const std::string& name) {
  UrdfPrepared out;
  TiXmlDocument doc;
  doc.Parse(text.c_str());
  if (doc.Error()) {
    Fail(name, "malformed XML at line " + std::to_string(doc.ErrorRow()) + ", column " +
                   std::to_string(doc.ErrorCol()) + ": " + doc.ErrorDesc());
  }
  TiXmlElement* robot = doc.FirstChildElement("robot");
  if (robot == nullptr) Fail(name, "not a URDF: the document has no <robot> element");
  for (TiXmlElement* j = robot->FirstChildElement("joint"); j != nullptr;
       j = j->NextSiblingElement("joint")) {
    const char* joint = j->Attribute("name");
    const char* type = j->Attribute("type");
    if (joint == nullptr || type == nullptr) continue;  // urdfdom reports it
    TiXmlElement* limit = j->FirstChildElement("limit");
    const std::string t = type;
    if (limit == nullptr && (t == "revolute" || t == "prismatic")) {
      // A placeholder urdfdom accepts; the joint may not be planned (LoadRobotDescription).
      out.unlimited.insert(joint);
      TiXmlElement placeholder("limit");
      placeholder.SetAttribute("lower", "0");
      placeholder.SetAttribute("upper", "0");
      placeholder.SetAttribute("effort", "0");
      placeholder.SetAttribute("velocity", "0");
      j->InsertEndChild(placeholder);
      continue;
    }
    if (limit == nullptr) continue;
    const char* value = limit->Attribute("drake:acceleration");
    if (value == nullptr) continue;
    char* end = nullptr;
    const double a = std::strtod(value, &end);
    if (end == value || *end != '\0' || !(a > 0.0 && a <= kMaxRate)) {
      Fail(name, std::string("joint '") + joint + "': drake:acceleration \"" + value +
                     "\" is not a number in (0, " + Num(kMaxRate) + "]");
    }
    out.vendor_acceleration[joint] = a;
  }
  // Drake's convention: "world" is a link every file may attach to without declaring it.
  bool world_declared = false;
  bool world_used = false;
  for (const TiXmlElement* l = robot->FirstChildElement("link"); l != nullptr;
       l = l->NextSiblingElement("link")) {
    const char* n = l->Attribute("name");
    world_declared = world_declared || (n != nullptr && std::string(n) == "world");
  }
  for (const TiXmlElement* j = robot->FirstChildElement("joint"); j != nullptr;
       j = j->NextSiblingElement("joint")) {
    const TiXmlElement* parent = j->FirstChildElement("parent");
    const char* n = parent != nullptr ? parent->Attribute("link") : nullptr;
    world_used = world_used || (n != nullptr && std::string(n) == "world");
  }
  if (world_used && !world_declared) {
    TiXmlElement world("link");
    world.SetAttribute("name", "world");
    robot->InsertEndChild(world);
  }
  TiXmlPrinter printer;
  doc.Accept(&printer);
  out.text = printer.CStr();
  return out;
}

void CheckPose(const urdf::Pose& pose, const std::string& file, const std::string& what) {
  const double v[] = {pose.position.x, pose.position.y, pose.position.z, pose.rotation.x,
                      pose.rotation.y, pose.rotation.z, pose.rotation.w};
  for (const double x : v) {
    if (!std::isfinite(x) || std::abs(x) > kMaxMagnitude) {
      Fail(file, what + ": origin has a non-finite or out-of-range number (" + Num(x) + ")");
    }
  }
}

Eigen::Isometry3d ToIsometry(const urdf::Pose& pose) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  Eigen::Quaterniond q(pose.rotation.w, pose.rotation.x, pose.rotation.y, pose.rotation.z);
  // urdfdom builds the quaternion from rpy; a pure translation gives the identity exactly.
  if (!(q.w() == 1.0 && q.x() == 0.0 && q.y() == 0.0 && q.z() == 0.0)) {
    X.linear() = q.normalized().toRotationMatrix();
  }
  X.translation() = Eigen::Vector3d(pose.position.x, pose.position.y, pose.position.z);
  return X;
}

// Motion of a joint at position q: a rotation about or a translation along the unit axis.
Eigen::Isometry3d JointMotion(JointType type, const Eigen::Vector3d& axis, double q) {
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  if (q == 0.0) return X;
  if (type == JointType::kPrismatic) {
    X.translation() = q * axis;
  } else {
    X.linear() = Eigen::AngleAxisd(q, axis).toRotationMatrix();
  }
  return X;
}

// ---- Files -------------------------------------------------------------------------------

std::string ReadCapped(const std::filesystem::path& path, int64_t cap, const std::string& display,
                       const std::string& what) {
  std::error_code ec;
  const uintmax_t bytes = std::filesystem::file_size(path, ec);
  if (ec) Fail(display, "cannot read the " + what);
  if (bytes > static_cast<uintmax_t>(cap)) {
    Fail(display, std::to_string(bytes) + " bytes, over the " + what + " size cap of " +
                      std::to_string(cap));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(display, "cannot read the " + what);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// An assimp file system that opens nothing: a mesh is parsed from its bytes alone, so a
// reference inside it (an OBJ's mtllib) never makes the loader read another file.
class NoFiles final : public Assimp::IOSystem {
 public:
  bool Exists(const char* /*file*/) const override { return false; }
  char getOsSeparator() const override { return '/'; }
  Assimp::IOStream* Open(const char* /*file*/, const char* /*mode*/) override { return nullptr; }
  void Close(Assimp::IOStream* /*stream*/) override {}
};

std::shared_ptr<const TriangleMesh> LoadMesh(const RobotFile& file, const Eigen::Vector3d& scale,
                                             const RobotDescriptionParams& params) {
  const std::string bytes = ReadCapped(file.path, params.max_mesh_bytes, file.display, "mesh");
  std::string extension = file.path.extension().string();
  if (!extension.empty()) extension = extension.substr(1);
  std::transform(extension.begin(), extension.end(), extension.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (extension != "obj" && extension != "stl" && extension != "dae") {
    Fail(file.display, "mesh format '" + extension + "' is not supported (OBJ, STL or DAE)");
  }
  Assimp::Importer importer;
  importer.SetIOHandler(new NoFiles);  // the importer owns it
  const aiScene* scene = importer.ReadFileFromMemory(
      bytes.data(), bytes.size(),
      aiProcess_Triangulate | aiProcess_JoinIdenticalVertices | aiProcess_SortByPType,
      extension.c_str());
  if (scene == nullptr || scene->mRootNode == nullptr) {
    Fail(file.display, std::string("cannot read the mesh: ") + importer.GetErrorString());
  }
  auto mesh = std::make_shared<TriangleMesh>();
  std::vector<Eigen::Vector3d> vertices;
  std::vector<Eigen::Vector3i> triangles;
  // Every mesh of every node, in the file's root frame.
  const std::function<void(const aiNode*, const aiMatrix4x4&)> visit =
      [&](const aiNode* node, const aiMatrix4x4& parent) {
        const aiMatrix4x4 X = parent * node->mTransformation;
        for (unsigned m = 0; m < node->mNumMeshes; ++m) {
          const aiMesh* part = scene->mMeshes[node->mMeshes[m]];
          const int offset = static_cast<int>(vertices.size());
          for (unsigned v = 0; v < part->mNumVertices; ++v) {
            const aiVector3D p = X * part->mVertices[v];
            vertices.emplace_back(scale.x() * p.x, scale.y() * p.y, scale.z() * p.z);
          }
          for (unsigned f = 0; f < part->mNumFaces; ++f) {
            const aiFace& face = part->mFaces[f];
            if (face.mNumIndices != 3) continue;  // points and lines carry no volume
            triangles.emplace_back(offset + static_cast<int>(face.mIndices[0]),
                                   offset + static_cast<int>(face.mIndices[1]),
                                   offset + static_cast<int>(face.mIndices[2]));
          }
          if (static_cast<int64_t>(triangles.size()) > params.max_mesh_triangles) {
            Fail(file.display, "more than " + std::to_string(params.max_mesh_triangles) +
                                   " triangles, over the mesh cap");
          }
        }
        for (unsigned c = 0; c < node->mNumChildren; ++c) visit(node->mChildren[c], X);
      };
  visit(scene->mRootNode, aiMatrix4x4());
  if (triangles.empty()) Fail(file.display, "the mesh has no triangles");
  mesh->vertices.resize(3, static_cast<Eigen::Index>(vertices.size()));
  for (size_t i = 0; i < vertices.size(); ++i) {
    mesh->vertices.col(static_cast<Eigen::Index>(i)) = vertices[i];
  }
  mesh->triangles.resize(3, static_cast<Eigen::Index>(triangles.size()));
  for (size_t i = 0; i < triangles.size(); ++i) {
    mesh->triangles.col(static_cast<Eigen::Index>(i)) = triangles[i];
  }
  if (!mesh->vertices.allFinite() || mesh->vertices.cwiseAbs().maxCoeff() > kMaxMagnitude) {
    Fail(file.display, "the mesh has non-finite or out-of-range vertices");
  }
  return mesh;
}

// ---- Description file ---------------------------------------------------------------------

// What a description file may say (robots/README.md has the format).
struct DescriptionSphere {
  std::string name;
  std::string link;
  Eigen::Vector3d center;
  double radius = 0.0;
};
struct DescriptionSegment {
  std::string link;
  Eigen::Vector3d from, to;
  bool include_end = true;
};
struct Description {
  std::map<std::string, double> acceleration;
  std::map<std::string, double> velocity;
  std::map<std::string, double> noise;
  std::vector<DescriptionSphere> spheres;
  std::set<std::string> skip_static;
  bool urdf_collision = true;
  std::optional<double> sphere_tolerance;
  bool points_given = false;
  bool point_sphere_centres = true;
  std::optional<double> point_spacing;
  std::vector<DescriptionSegment> segments;
};

class Reader {
 public:
  Reader(const json& j, std::string pointer, const std::string& file,
         const std::vector<const char*>& allowed)
      : j_(j), pointer_(std::move(pointer)), file_(file) {
    if (!j.is_object()) Bad("expected an object, got " + std::string(j.type_name()));
    for (const auto& item : j.items()) {
      if (std::find_if(allowed.begin(), allowed.end(),
                       [&](const char* a) { return item.key() == a; }) == allowed.end()) {
        std::string list;
        for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
        Fail(file_, pointer_ + "/" + item.key() + ": unknown key (allowed: " + list + ")");
      }
    }
  }
  [[noreturn]] void Bad(const std::string& what, const std::string& key = "") const {
    Fail(file_, (pointer_.empty() && key.empty() ? "/" : pointer_) +
                    (key.empty() ? "" : "/" + key) + ": " + what);
  }
  [[nodiscard]] bool Has(const char* key) const { return j_.contains(key); }
  [[nodiscard]] const json& At(const char* key) const {
    if (!j_.contains(key)) Bad(std::string("missing required field '") + key + "'");
    return j_.at(key);
  }
  [[nodiscard]] std::string Pointer(const std::string& key) const { return pointer_ + "/" + key; }
  [[nodiscard]] double Number(const char* key, double lo, double hi) const {
    return NumberAt(At(key), Pointer(key), lo, hi);
  }
  [[nodiscard]] double NumberAt(const json& v, const std::string& pointer, double lo,
                                double hi) const {
    if (!v.is_number()) Fail(file_, pointer + ": expected a number");
    const double x = v.get<double>();
    if (!(x >= lo && x <= hi)) {
      Fail(file_, pointer + ": " + Num(x) + " is outside [" + Num(lo) + ", " + Num(hi) + "]");
    }
    return x;
  }
  [[nodiscard]] std::string String(const char* key) const {
    const json& v = At(key);
    if (!v.is_string()) Bad("expected a string", key);
    return v.get<std::string>();
  }
  [[nodiscard]] bool Bool(const char* key) const {
    const json& v = At(key);
    if (!v.is_boolean()) Bad("expected true or false", key);
    return v.get<bool>();
  }
  [[nodiscard]] Eigen::Vector3d Vec3(const char* key) const {
    const json& v = At(key);
    if (!v.is_array() || v.size() != 3) Bad("expected an array of 3 numbers", key);
    Eigen::Vector3d out;
    for (int i = 0; i < 3; ++i) {
      out[i] = NumberAt(v[static_cast<size_t>(i)], Pointer(key) + "/" + std::to_string(i),
                        -kMaxMagnitude, kMaxMagnitude);
    }
    return out;
  }
  [[nodiscard]] std::map<std::string, double> PositiveMap(const char* key) const {
    const json& v = At(key);
    if (!v.is_object()) Bad("expected an object of joint names to numbers", key);
    std::map<std::string, double> out;
    for (const auto& item : v.items()) {
      out[item.key()] = NumberAt(item.value(), Pointer(key) + "/" + item.key(), 1e-9, kMaxRate);
    }
    return out;
  }
  [[nodiscard]] const std::string& file() const { return file_; }

 private:
  const json& j_;
  std::string pointer_;
  const std::string& file_;
};

Description ParseDescription(const std::string& text, const std::string& file) {
  json root;
  try {
    root = json::parse(text);
  } catch (const json::exception& e) {
    Fail(file, std::string("invalid JSON: ") + e.what());
  }
  const Reader top(root, "", file,
                   {"format", "version", "name", "description", "provenance", "acceleration_limits",
                    "velocity_limits", "stomp_stddev", "spheres", "urdf_collision",
                    "sphere_tolerance", "skip_static_links", "interference_points"});
  if (top.String("format") != kDescriptionFormat) {
    top.Bad(std::string("expected \"") + kDescriptionFormat + "\"", "format");
  }
  {
    const json& v = top.At("version");
    if (!v.is_number_integer() || v.get<int64_t>() != kDescriptionVersion) {
      top.Bad("unsupported version " + v.dump() + " (this build reads " +
                  std::to_string(kDescriptionVersion) + ")",
              "version");
    }
  }
  for (const char* key : {"name", "description", "provenance"}) {
    if (top.Has(key)) (void)top.String(key);
  }
  Description d;
  if (top.Has("acceleration_limits")) d.acceleration = top.PositiveMap("acceleration_limits");
  if (top.Has("velocity_limits")) d.velocity = top.PositiveMap("velocity_limits");
  if (top.Has("stomp_stddev")) d.noise = top.PositiveMap("stomp_stddev");
  if (top.Has("urdf_collision")) d.urdf_collision = top.Bool("urdf_collision");
  if (top.Has("sphere_tolerance")) d.sphere_tolerance = top.Number("sphere_tolerance", 1e-4, 1.0);
  if (top.Has("spheres")) {
    const json& list = top.At("spheres");
    if (!list.is_array()) top.Bad("expected an array", "spheres");
    std::set<std::string> names;
    for (size_t i = 0; i < list.size(); ++i) {
      const Reader s(list[i], "/spheres/" + std::to_string(i), file,
                     {"name", "link", "center", "radius"});
      DescriptionSphere sphere;
      sphere.link = s.String("link");
      sphere.name = s.Has("name") ? s.String("name") : sphere.link + "/" + std::to_string(i);
      if (!names.insert(sphere.name).second) s.Bad("duplicate sphere name '" + sphere.name + "'");
      sphere.center = s.Vec3("center");
      sphere.radius = s.Number("radius", 1e-4, 10.0);
      d.spheres.push_back(std::move(sphere));
    }
  }
  if (top.Has("skip_static_links")) {
    const json& list = top.At("skip_static_links");
    if (!list.is_array()) top.Bad("expected an array of link names", "skip_static_links");
    for (const json& v : list) {
      if (!v.is_string()) top.Bad("expected an array of link names", "skip_static_links");
      d.skip_static.insert(v.get<std::string>());
    }
  }
  if (top.Has("interference_points")) {
    d.points_given = true;
    const Reader p(top.At("interference_points"), "/interference_points", file,
                   {"sphere_centres", "spacing", "segments"});
    if (p.Has("sphere_centres")) d.point_sphere_centres = p.Bool("sphere_centres");
    if (p.Has("spacing")) d.point_spacing = p.Number("spacing", 1e-3, 10.0);
    if (p.Has("segments")) {
      const json& list = p.At("segments");
      if (!list.is_array()) p.Bad("expected an array", "segments");
      for (size_t i = 0; i < list.size(); ++i) {
        const Reader s(list[i], "/interference_points/segments/" + std::to_string(i), file,
                       {"link", "from", "to", "include_end"});
        DescriptionSegment seg;
        seg.link = s.String("link");
        seg.from = s.Vec3("from");
        seg.to = s.Vec3("to");
        if (s.Has("include_end")) seg.include_end = s.Bool("include_end");
        d.segments.push_back(std::move(seg));
      }
    }
  }
  return d;
}

// Points every `spacing` from `from` to `to` (both in `frame`), the end point included or not.
void AddSegmentPoints(int frame, const Eigen::Vector3d& from, const Eigen::Vector3d& to,
                      double spacing, bool include_end, std::vector<BodyPoint>* out) {
  const double length = (to - from).norm();
  if (!(length > 0.0)) {
    if (include_end) out->push_back({frame, from});
    return;
  }
  const Eigen::Vector3d direction = (to - from) / length;
  const int count = static_cast<int>(std::floor(length / spacing + 1e-9));
  for (int i = 0; i <= count; ++i) {
    const double s = std::min(i * spacing, length);
    if (!include_end && s >= length - 1e-12) break;
    out->push_back({frame, from + s * direction});
  }
  if (include_end && count * spacing < length - 1e-12) out->push_back({frame, to});
}

}  // namespace

const char* ToString(JointType type) {
  switch (type) {
    case JointType::kRevolute:
      return "revolute";
    case JointType::kContinuous:
      return "continuous";
    case JointType::kPrismatic:
      return "prismatic";
  }
  return "unknown";
}

const LinkFrame* RobotDescription::FindLink(const std::string& link_name) const {
  for (const LinkFrame& l : links) {
    if (l.name == link_name) return &l;
  }
  return nullptr;
}

RobotSearchPath RobotSearchPath::Parse(const std::string& colon_separated) {
  RobotSearchPath path;
  std::string entry;
  std::istringstream in(colon_separated);
  while (std::getline(in, entry, ':')) {
    if (!entry.empty()) path.dirs.emplace_back(entry);
  }
  return path;
}

RobotSearchPath DefaultRobotSearchPath() {
  RobotSearchPath path;
  if (const char* env = std::getenv("FORESIGHT_ROBOT_PATH")) path = RobotSearchPath::Parse(env);
  for (const char* dir : {FORESIGHT_SOURCE_ROBOTS_DIR, "/usr/share/foresight/robots"}) {
    std::error_code ec;
    if (std::filesystem::is_directory(dir, ec)) path.dirs.emplace_back(dir);
  }
  return path;
}

std::string RobotSearchPath::ToString() const {
  std::string out;
  for (const std::filesystem::path& d : dirs) out += (out.empty() ? "" : ":") + d.string();
  return out;
}

RobotFile ResolveRobotFile(const std::string& name, const RobotSearchPath& path,
                           const std::string& relative_to, const std::string& what) {
  constexpr const char* kPackage = "package://";
  std::string relative;
  if (name.rfind(kPackage, 0) == 0) {
    relative = name.substr(std::char_traits<char>::length(kPackage));
  } else if (name.find("://") != std::string::npos) {
    throw std::invalid_argument(what + " '" + name +
                                "': only package:// names and relative paths inside the robot "
                                "search path are read");
  } else if (!name.empty() && name.front() == '/') {
    throw std::invalid_argument(what + " '" + name +
                                "' must be a relative path inside the robot search path");
  } else {
    relative = (std::filesystem::path(relative_to) / name).lexically_normal().generic_string();
  }
  const common::ConfinedFile found =
      common::ResolveConfined(relative, path.dirs, what, "the robot search path");
  RobotFile file;
  file.path = found.path;
  file.display = std::filesystem::path(relative).lexically_normal().generic_string();
  for (size_t i = 0; i < path.dirs.size(); ++i) {
    std::error_code ec;
    const std::filesystem::path root = std::filesystem::canonical(path.dirs[i], ec);
    if (ec) continue;
    const std::filesystem::path candidate =
        std::filesystem::weakly_canonical(root / file.display, ec);
    if (!ec && candidate == found.path) {
      file.dir = static_cast<int>(i);
      break;
    }
  }
  return file;
}

RobotDescription LoadRobotDescription(const RobotSource& source, const RobotSearchPath& path,
                                      const RobotDescriptionParams& params) {
  const std::string file = source.urdf_file ? source.urdf_file->display : "inline URDF";
  if (!(params.cover.tolerance > 0.0) || params.max_spheres < 1 ||
      params.max_spheres > kMaxSpheres ||
      !(params.default_acceleration > 0.0 && params.default_acceleration <= kMaxRate) ||
      !(params.point_spacing > 0.0 && std::isfinite(params.point_spacing))) {
    throw std::invalid_argument("RobotDescriptionParams: invalid caps or defaults");
  }
  if (static_cast<int64_t>(source.urdf_text.size()) > params.max_urdf_bytes) {
    Fail(file, std::to_string(source.urdf_text.size()) + " bytes, over the URDF size cap of " +
                   std::to_string(params.max_urdf_bytes));
  }
  if (static_cast<int64_t>(source.description_text.size()) > params.max_description_bytes) {
    Fail(source.description_name.empty() ? "robot description" : source.description_name,
         std::to_string(source.description_text.size()) +
             " bytes, over the description size cap of " +
             std::to_string(params.max_description_bytes));
  }
  const UrdfPrepared prepared = PrepareUrdf(source.urdf_text, file);
  const std::map<std::string, double>& vendor_acceleration = prepared.vendor_acceleration;
  const urdf::ModelInterfaceSharedPtr model = ParseUrdf(prepared.text, file);
  if (!source.urdf_file) {
    // An inline URDF names no collision file at all, on the chain or off it (visual meshes are
    // never read).
    for (const auto& [lname, link] : model->links_) {
      for (const urdf::CollisionSharedPtr& c : link->collision_array) {
        if (c && c->geometry && c->geometry->type == urdf::Geometry::MESH) {
          Fail(file, "link '" + lname + "': mesh '" +
                         static_cast<const urdf::Mesh&>(*c->geometry).filename +
                         "': an inline URDF may not name files (give the link's spheres in the "
                         "robot description instead)");
        }
      }
    }
  }
  Description desc;
  const std::string desc_file =
      source.description_name.empty() ? "robot description" : source.description_name;
  if (!source.description_text.empty()) desc = ParseDescription(source.description_text, desc_file);

  RobotDescription out;
  out.name = model->getName();
  out.urdf = file;
  out.base_link = source.base_link;
  out.tip_link = source.tip_link;
  out.sphere_tolerance = desc.sphere_tolerance.value_or(params.cover.tolerance);
  out.default_acceleration = params.default_acceleration;

  const auto link_names = [&]() {
    std::string list;
    int shown = 0;
    for (const auto& [n, l] : model->links_) {
      if (shown++ == 12) {
        list += ", ...";
        break;
      }
      list += (list.empty() ? "" : ", ") + n;
    }
    return list;
  };
  if (source.base_link.empty() || !model->getLink(source.base_link)) {
    Fail(file, "base link '" + source.base_link +
                   "' is not a link of the URDF (links: " + link_names() + ")");
  }
  if (source.tip_link.empty() || !model->getLink(source.tip_link)) {
    Fail(file, "tip link '" + source.tip_link +
                   "' is not a link of the URDF (links: " + link_names() + ")");
  }

  // Every joint's number checks once: origins, axes, limits.
  for (const auto& [jname, joint] : model->joints_) {
    CheckPose(joint->parent_to_joint_origin_transform, file, "joint '" + jname + "'");
    if (joint->type == urdf::Joint::REVOLUTE || joint->type == urdf::Joint::PRISMATIC ||
        joint->type == urdf::Joint::CONTINUOUS) {
      const Eigen::Vector3d axis(joint->axis.x, joint->axis.y, joint->axis.z);
      if (!axis.allFinite() || !(axis.norm() > 1e-9) ||
          axis.cwiseAbs().maxCoeff() > kMaxMagnitude) {
        Fail(file, "joint '" + jname + "': axis must be finite and non-zero");
      }
    }
    if (joint->limits && joint->type != urdf::Joint::CONTINUOUS) {
      const double lo = joint->limits->lower;
      const double hi = joint->limits->upper;
      if (!std::isfinite(lo) || !std::isfinite(hi) || std::abs(lo) > kMaxMagnitude ||
          std::abs(hi) > kMaxMagnitude) {
        Fail(file, "joint '" + jname + "': position limits must be finite, got [" + Num(lo) + ", " +
                       Num(hi) + "]");
      }
      if (lo > hi && joint->type != urdf::Joint::FIXED) {
        Fail(file,
             "joint '" + jname + "': lower limit " + Num(lo) + " is above upper limit " + Num(hi));
      }
    }
  }
  for (const auto& [held, value] : source.held_joints) {
    const urdf::JointConstSharedPtr j = model->getJoint(held);
    if (!j) Fail(file, "held joint '" + held + "' is not a joint of the URDF");
    if (!std::isfinite(value) || std::abs(value) > kMaxMagnitude) {
      Fail(file, "held joint '" + held + "': position " + Num(value) + " is not finite");
    }
    if (j->limits && j->type != urdf::Joint::CONTINUOUS && j->type != urdf::Joint::FIXED &&
        !prepared.unlimited.count(held) && (value < j->limits->lower || value > j->limits->upper)) {
      Fail(file, "held joint '" + held + "': position " + Num(value) + " is outside its limits [" +
                     Num(j->limits->lower) + ", " + Num(j->limits->upper) + "]");
    }
  }

  // The chain: from the tip up to the base.
  std::vector<urdf::JointConstSharedPtr> path_joints;
  {
    urdf::LinkConstSharedPtr link = model->getLink(source.tip_link);
    while (link->name != source.base_link) {
      if (!link->parent_joint) {
        Fail(file, "tip link '" + source.tip_link + "' is not below base link '" +
                       source.base_link + "': they are not connected by a chain from base to tip");
      }
      path_joints.push_back(link->parent_joint);
      link = link->getParent();
      if (!link) Fail(file, "link '" + path_joints.back()->child_link_name + "' has no parent");
    }
    std::reverse(path_joints.begin(), path_joints.end());
  }
  std::map<std::string, int> chain_index;  // movable chain joint -> index
  for (const urdf::JointConstSharedPtr& j : path_joints) {
    if (source.held_joints.count(j->name) || j->type == urdf::Joint::FIXED) continue;
    if (j->type == urdf::Joint::PLANAR || j->type == urdf::Joint::FLOATING) {
      Fail(file, "joint '" + j->name +
                     "' of the chain is planar or floating, which the planner does not drive; "
                     "choose a base link below it");
    }
    if (j->type == urdf::Joint::UNKNOWN) Fail(file, "joint '" + j->name + "' has no known type");
    if (j->mimic) {
      Fail(file, "joint '" + j->name + "' of the chain mimics '" + j->mimic->joint_name +
                     "'; coupled joints cannot be planned (hold it at a position instead)");
    }
    JointInfo info;
    info.name = j->name;
    info.type = j->type == urdf::Joint::REVOLUTE     ? JointType::kRevolute
                : j->type == urdf::Joint::CONTINUOUS ? JointType::kContinuous
                                                     : JointType::kPrismatic;
    if (info.type == JointType::kContinuous) {
      info.lower = -kInf;
      info.upper = kInf;
    } else {
      if (!j->limits || prepared.unlimited.count(j->name)) {
        Fail(file, "joint '" + j->name +
                       "' of the chain has no <limit> (position limits are "
                       "required for a revolute or prismatic joint)");
      }
      info.lower = j->limits->lower;
      info.upper = j->limits->upper;
    }
    if (const auto it = desc.velocity.find(j->name); it != desc.velocity.end()) {
      info.velocity = it->second;
      info.velocity_source = "description";
    } else {
      const double v = j->limits ? j->limits->velocity : 0.0;
      if (!(v > 0.0 && v <= kMaxRate)) {
        Fail(file, "joint '" + j->name + "': velocity limit " + Num(v) +
                       " must be positive (give it in the URDF's <limit velocity> or the "
                       "description's velocity_limits)");
      }
      info.velocity = v;
      info.velocity_source = "urdf";
    }
    info.effort = j->limits ? j->limits->effort : 0.0;
    if (const auto it = desc.acceleration.find(j->name); it != desc.acceleration.end()) {
      info.acceleration = it->second;
      info.acceleration_source = "description";
    } else if (const auto v = vendor_acceleration.find(j->name); v != vendor_acceleration.end()) {
      info.acceleration = v->second;
      info.acceleration_source = "urdf";
    } else {
      info.acceleration = params.default_acceleration;
      info.acceleration_source = "default";
    }
    if (const auto it = desc.noise.find(j->name); it != desc.noise.end()) {
      info.noise_stddev = it->second;
    } else {
      info.noise_stddev =
          info.type == JointType::kPrismatic ? kDefaultPrismaticNoise : kDefaultRotaryNoise;
    }
    chain_index[j->name] = static_cast<int>(out.joints.size());
    out.joints.push_back(std::move(info));
  }
  if (out.joints.empty()) {
    Fail(file, "the chain from '" + source.base_link + "' to '" + source.tip_link +
                   "' has no movable joint");
  }
  if (out.dof() > kMaxDof) {
    Fail(file, "the chain has " + std::to_string(out.dof()) + " movable joints, more than " +
                   std::to_string(kMaxDof));
  }
  for (const auto& [name, v] : desc.acceleration) {
    if (!chain_index.count(name)) {
      Fail(desc_file, "/acceleration_limits/" + name + ": not a movable joint of the chain");
    }
  }
  for (const auto& [name, v] : desc.velocity) {
    if (!chain_index.count(name)) {
      Fail(desc_file, "/velocity_limits/" + name + ": not a movable joint of the chain");
    }
  }
  for (const auto& [name, v] : desc.noise) {
    if (!chain_index.count(name)) {
      Fail(desc_file, "/stomp_stddev/" + name + ": not a movable joint of the chain");
    }
  }

  // Held positions of joints that do not move with the plan: given, else the leader's for a
  // mimic joint, else 0 clamped into the limits.
  std::map<std::string, double> held;
  std::set<std::string> visiting;
  const std::function<double(const urdf::JointConstSharedPtr&)> held_value =
      [&](const urdf::JointConstSharedPtr& j) -> double {
    if (const auto it = held.find(j->name); it != held.end()) return it->second;
    double v = 0.0;
    if (const auto it = source.held_joints.find(j->name); it != source.held_joints.end()) {
      v = it->second;
    } else if (j->mimic) {
      const urdf::JointConstSharedPtr leader = model->getJoint(j->mimic->joint_name);
      if (!leader) {
        Fail(file, "joint '" + j->name + "' mimics unknown joint '" + j->mimic->joint_name + "'");
      }
      if (!visiting.insert(j->name).second) {
        Fail(file, "joint '" + j->name + "': mimic joints form a cycle");
      }
      if (chain_index.count(leader->name)) {
        Fail(file, "joint '" + j->name + "' mimics chain joint '" + leader->name +
                       "'; coupled joints cannot be planned");
      }
      v = j->mimic->multiplier * held_value(leader) + j->mimic->offset;
      if (!std::isfinite(v) || std::abs(v) > kMaxMagnitude) {
        Fail(file, "joint '" + j->name + "': mimic position " + Num(v) + " out of range");
      }
    } else if (j->limits && j->type != urdf::Joint::CONTINUOUS &&
               !prepared.unlimited.count(j->name)) {
      v = std::clamp(0.0, j->limits->lower, j->limits->upper);
    }
    held[j->name] = v;
    return v;
  };

  // Frames: walk the tree below the base; a chain joint starts a new frame, any other joint is
  // folded into its parent's frame at its held position.
  out.chain.resize(out.joints.size());
  {
    struct Item {
      urdf::LinkConstSharedPtr link;
      int frame;
      Eigen::Isometry3d X_FL;
    };
    std::vector<Item> stack = {
        {model->getLink(source.base_link), 0, Eigen::Isometry3d::Identity()}};
    while (!stack.empty()) {
      const Item item = stack.back();
      stack.pop_back();
      out.links.push_back({item.link->name, item.frame, item.X_FL});
      // Children in reverse so that the walk visits them in file order.
      for (auto it = item.link->child_joints.rbegin(); it != item.link->child_joints.rend(); ++it) {
        const urdf::JointConstSharedPtr& j = *it;
        const urdf::LinkConstSharedPtr child = model->getLink(j->child_link_name);
        if (!child) continue;
        const Eigen::Isometry3d X_PJ = item.X_FL * ToIsometry(j->parent_to_joint_origin_transform);
        Eigen::Vector3d axis(j->axis.x, j->axis.y, j->axis.z);
        if (axis.norm() > 0.0) axis.normalize();
        if (const auto c = chain_index.find(j->name); c != chain_index.end()) {
          out.chain[static_cast<size_t>(c->second)] = {X_PJ, axis};
          stack.push_back({child, c->second + 1, Eigen::Isometry3d::Identity()});
          continue;
        }
        Eigen::Isometry3d X = X_PJ;
        if (j->type == urdf::Joint::REVOLUTE || j->type == urdf::Joint::CONTINUOUS ||
            j->type == urdf::Joint::PRISMATIC) {
          const double v = held_value(j);
          if (v != 0.0) {
            X = X * JointMotion(j->type == urdf::Joint::PRISMATIC ? JointType::kPrismatic
                                                                  : JointType::kRevolute,
                                axis, v);
          }
          out.held_joints[j->name] = v;
        }
        stack.push_back({child, item.frame, X});
      }
    }
  }
  {
    const LinkFrame* tip = out.FindLink(source.tip_link);
    if (tip == nullptr) Fail(file, "tip link '" + source.tip_link + "' is not below the base");
    out.tip_frame = tip->frame;
    out.X_FTip = tip->X_FL;
  }

  // Collision geometry of every link that moves with the chain (frame >= 1); links of frame 0
  // never move relative to the mounting and belong in the scene as obstacles.
  std::map<std::string, std::vector<const DescriptionSphere*>> listed;
  for (const DescriptionSphere& s : desc.spheres) {
    const LinkFrame* link = out.FindLink(s.link);
    if (link == nullptr) Fail(desc_file, "sphere '" + s.name + "': unknown link '" + s.link + "'");
    listed[s.link].push_back(&s);
  }
  for (const std::string& l : desc.skip_static) {
    if (out.FindLink(l) == nullptr) Fail(desc_file, "/skip_static_links: unknown link '" + l + "'");
  }
  SphereCoverParams cover_params = params.cover;
  cover_params.tolerance = out.sphere_tolerance;
  const std::string urdf_dir =
      source.urdf_file
          ? std::filesystem::path(source.urdf_file->display).parent_path().generic_string()
          : std::string();
  for (const LinkFrame& link : out.links) {
    LinkCover lc;
    lc.link = link.name;
    lc.frame = link.frame;
    const bool check_static = desc.skip_static.count(link.name) == 0;
    const size_t before = out.spheres.size();
    if (const auto it = listed.find(link.name); it != listed.end()) {
      if (link.frame == 0) {
        Fail(desc_file, "link '" + link.name +
                            "' does not move with the chain; its spheres would be static "
                            "(make them scene obstacles)");
      }
      lc.source = "description";
      for (const DescriptionSphere* s : it->second) {
        out.spheres.push_back(
            {s->name, link.name, link.frame, link.X_FL * s->center, s->radius, check_static});
      }
    } else if (desc.urdf_collision && link.frame > 0) {
      const urdf::LinkConstSharedPtr ulink = model->getLink(link.name);
      int index = 0;
      for (const urdf::CollisionSharedPtr& c : ulink->collision_array) {
        if (!c || !c->geometry) continue;
        const std::string where =
            file + ": link '" + link.name + "' collision " + std::to_string(index++);
        CheckPose(c->origin, file, "link '" + link.name + "' collision");
        LinkShape shape;
        shape.X_LS = ToIsometry(c->origin);
        shape.source = where;
        switch (c->geometry->type) {
          case urdf::Geometry::SPHERE:
            shape.kind = LinkShape::Kind::kSphere;
            shape.radius = static_cast<const urdf::Sphere&>(*c->geometry).radius;
            break;
          case urdf::Geometry::BOX: {
            const urdf::Vector3& d = static_cast<const urdf::Box&>(*c->geometry).dim;
            shape.kind = LinkShape::Kind::kBox;
            shape.size = Eigen::Vector3d(d.x, d.y, d.z);
            break;
          }
          case urdf::Geometry::CYLINDER: {
            const auto& cyl = static_cast<const urdf::Cylinder&>(*c->geometry);
            shape.kind = LinkShape::Kind::kCylinder;
            shape.radius = cyl.radius;
            shape.length = cyl.length;
            break;
          }
          case urdf::Geometry::MESH: {
            const auto& m = static_cast<const urdf::Mesh&>(*c->geometry);
            if (!source.urdf_file) {
              Fail(file, "link '" + link.name + "': mesh '" + m.filename +
                             "': an inline URDF may not name files (give the link's spheres in "
                             "the robot description instead)");
            }
            const Eigen::Vector3d scale(m.scale.x, m.scale.y, m.scale.z);
            if (!scale.allFinite() || !(scale.array() > 0.0).all() ||
                scale.maxCoeff() > kMaxMagnitude) {
              Fail(file, "link '" + link.name + "': mesh scale must be positive and finite");
            }
            RobotFile mesh_file;
            try {
              mesh_file = ResolveRobotFile(m.filename, path, urdf_dir, "mesh");
            } catch (const std::invalid_argument& e) {
              Fail(file, "link '" + link.name + "': " + e.what());
            }
            shape.kind = LinkShape::Kind::kMesh;
            shape.mesh = LoadMesh(mesh_file, scale, params);
            shape.source = where + " (mesh " + mesh_file.display + ")";
            break;
          }
        }
        const ShapeCover cover = CoverShape(shape, cover_params);
        ++lc.shapes;
        lc.excess = std::max(lc.excess, cover.excess);
        for (const CoverSphere& s : cover.spheres) {
          out.spheres.push_back({link.name + "/" + std::to_string(out.spheres.size() - before),
                                 link.name, link.frame, link.X_FL * s.p_LC, s.radius,
                                 check_static});
        }
        if (static_cast<int>(out.spheres.size()) > params.max_spheres) {
          Fail(file, "the sphere cover needs more than " + std::to_string(params.max_spheres) +
                         " spheres (cap); raise the description's sphere_tolerance or list "
                         "spheres per link");
        }
      }
      lc.source = lc.shapes > 0 ? "urdf" : "none";
    } else {
      lc.source = "none";
    }
    lc.spheres = static_cast<int>(out.spheres.size() - before);
    if (lc.spheres > 0) out.covers.push_back(lc);
  }
  if (static_cast<int>(out.spheres.size()) > params.max_spheres) {
    Fail(desc_file, std::to_string(out.spheres.size()) + " spheres, over the cap of " +
                        std::to_string(params.max_spheres));
  }
  if (out.spheres.empty()) {
    Fail(file,
         "no link that moves with the chain has collision geometry (spheres, boxes, "
         "cylinders or meshes, or spheres in the robot description)");
  }

  // Interference points: sphere centres, then points along the chain's segments.
  const double spacing = desc.point_spacing.value_or(params.point_spacing);
  if (!desc.points_given || desc.point_sphere_centres) {
    for (const CollisionSphere& s : out.spheres) out.points.push_back({s.frame, s.p_FC});
  }
  if (desc.points_given) {
    for (const DescriptionSegment& seg : desc.segments) {
      const LinkFrame* link = out.FindLink(seg.link);
      if (link == nullptr) Fail(desc_file, "interference segment: unknown link '" + seg.link + "'");
      AddSegmentPoints(link->frame, link->X_FL * seg.from, link->X_FL * seg.to, spacing,
                       seg.include_end, &out.points);
    }
  } else {
    // From each movable joint's origin to the next one's, and from the last to the tip.
    for (int i = 0; i < out.dof(); ++i) {
      Eigen::Vector3d to = Eigen::Vector3d::Zero();
      if (i + 1 < out.dof()) {
        to = out.chain[static_cast<size_t>(i) + 1].X_PJ.translation();
      } else if (out.tip_frame == i + 1) {
        to = out.X_FTip.translation();
      }
      AddSegmentPoints(i + 1, Eigen::Vector3d::Zero(), to, spacing, i + 1 == out.dof(),
                       &out.points);
    }
  }
  if (static_cast<int>(out.points.size()) > kMaxPoints) {
    Fail(desc_file, std::to_string(out.points.size()) + " interference points, over the cap of " +
                        std::to_string(kMaxPoints) + " (raise the spacing)");
  }
  std::stable_sort(
      out.spheres.begin(), out.spheres.end(),
      [](const CollisionSphere& a, const CollisionSphere& b) { return a.frame < b.frame; });
  std::stable_sort(out.points.begin(), out.points.end(),
                   [](const BodyPoint& a, const BodyPoint& b) { return a.frame < b.frame; });
  return out;
}

}  // namespace foresight::planning
