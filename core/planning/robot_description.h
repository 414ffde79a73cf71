#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/planning/sphere_cover.h"

namespace foresight::planning {

// Largest number of movable joints of a planning chain (the fixed-size FK and cost scratch).
inline constexpr int kMaxDof = 16;
// Largest number of collision spheres of a robot (RobotDescriptionParams::max_spheres may be
// lower, never higher: the cost's per-waypoint batches are this large).
inline constexpr int kMaxSpheres = 512;
// Largest number of interference points of a robot (the same batches).
inline constexpr int kMaxPoints = 1024;

// STOMP noise standard deviation of a joint the description gives none for: rad for revolute
// and continuous joints (about the mid-trajectory detour STOMP explores), m for prismatic ones.
inline constexpr double kDefaultRotaryNoise = 0.3;
inline constexpr double kDefaultPrismaticNoise = 0.05;

enum class JointType { kRevolute, kContinuous, kPrismatic };
[[nodiscard]] const char* ToString(JointType type);

// One movable joint of the planning chain, with the limits in force (rad or m for positions).
struct JointInfo {
  std::string name;
  JointType type = JointType::kRevolute;
  double lower = 0.0;         // position limit; -inf for a continuous joint
  double upper = 0.0;         // position limit; +inf for a continuous joint
  double velocity = 0.0;      // |velocity| limit, rad/s or m/s (> 0)
  double acceleration = 0.0;  // |acceleration| limit, rad/s^2 or m/s^2 (> 0)
  double effort = 0.0;        // effort limit from the URDF, N m or N (informational)
  // Where the acceleration limit came from: "urdf" (the `drake:acceleration` attribute of
  // <limit>), "description" (the robot description file) or "default"
  // (RobotDescriptionParams::default_acceleration).
  std::string acceleration_source;
  std::string velocity_source;  // "urdf" or "description"
  // STOMP's exploration noise for this joint, rad or m (> 0): the description's stomp_stddev,
  // else kDefaultRotaryNoise / kDefaultPrismaticNoise.
  double noise_stddev = 0.0;
};

// The fixed part and the motion of one chain joint: frame i+1 = frame i * X_PJ * motion(q_i).
// Fixed joints (and joints held at a stated position) between two movable joints are folded
// into X_PJ.
struct ChainJoint {
  Eigen::Isometry3d X_PJ = Eigen::Isometry3d::Identity();  // joint frame in frame i
  Eigen::Vector3d axis_J = Eigen::Vector3d::UnitZ();       // unit axis in the joint frame
};

// Where a link of the robot is: rigidly attached to chain frame `frame` (0 = the base link,
// which the mounting places in the world; i = the child link of movable joint i-1).
struct LinkFrame {
  std::string name;
  int frame = 0;
  Eigen::Isometry3d X_FL = Eigen::Isometry3d::Identity();  // link frame in that chain frame
};

// A collision sphere rigidly attached to one chain frame.
struct CollisionSphere {
  std::string name;                                // "<link>/<n>" for covers, else the file's
  std::string link;                                // the link it belongs to
  int frame = 0;                                   // chain frame the centre is fixed in
  Eigen::Vector3d p_FC = Eigen::Vector3d::Zero();  // centre in that frame, m
  double radius = 0.0;                             // m
  bool check_static = true;  // false: never tested against static obstacles (description)
};

// A point on the robot at which the interference (human occupancy) cost is sampled.
struct BodyPoint {
  int frame = 0;                                   // chain frame
  Eigen::Vector3d p_FP = Eigen::Vector3d::Zero();  // position in that frame, m
};

// How the collision model of one link came about (robot inspect, SessionStarted).
struct LinkCover {
  std::string link;
  int frame = 0;
  int shapes = 0;       // URDF collision shapes covered (0 when the description lists spheres)
  int spheres = 0;      // spheres of the link
  double excess = 0.0;  // worst measured distance of the link's spheres outside its shapes, m
  std::string source;   // "urdf", "description" or "none"
};

// Everything the planner needs of a robot, read from its URDF and optional description file, in
// the robot's own frames (the mounting in the world is RobotModel's). Immutable once built.
struct RobotDescription {
  std::string name;               // the URDF's robot name
  std::string urdf;               // where the URDF came from, for messages (file or "inline URDF")
  std::string base_link;          // chain base: frame 0
  std::string tip_link;           // chain tip (tool frame)
  std::vector<JointInfo> joints;  // movable chain joints, base to tip (size = DoF)
  std::vector<ChainJoint> chain;  // same order
  int tip_frame = 0;              // chain frame of the tip link (= DoF)
  Eigen::Isometry3d X_FTip = Eigen::Isometry3d::Identity();  // tip link in that frame
  std::vector<LinkFrame> links;  // every link attached to the chain, base first
  // Joint positions held fixed (off the chain, or locked in it): name -> rad or m.
  std::map<std::string, double> held_joints;
  std::vector<CollisionSphere> spheres;  // sorted by frame (stable)
  std::vector<BodyPoint> points;         // sorted by frame (stable)
  std::vector<LinkCover> covers;         // per link with collision geometry, link order
  double sphere_tolerance = 0.0;         // bound used for covered shapes, m
  double default_acceleration = 0.0;     // limit given to joints without one, rad/s^2 or m/s^2

  [[nodiscard]] int dof() const { return static_cast<int>(joints.size()); }
  // The link called `name`, or nullptr.
  [[nodiscard]] const LinkFrame* FindLink(const std::string& name) const;
};

// Files a robot may be read from: `package://NAME/REST` names resolve to DIR/NAME/REST for the
// first DIR of the search path that holds that file (the ROS_PACKAGE_PATH rule); no file outside
// the search path is ever read (common::ResolveConfined).
struct RobotSearchPath {
  std::vector<std::filesystem::path> dirs;

  // "DIR[:DIR...]" (empty entries ignored).
  [[nodiscard]] static RobotSearchPath Parse(const std::string& colon_separated);
  [[nodiscard]] std::string ToString() const;  // colon-separated
};

// The search path when none is given: the entries of the environment variable
// FORESIGHT_ROBOT_PATH, then this source tree's robots/ (a build run where it was built), then the
// installed /usr/share/foresight/robots.
[[nodiscard]] RobotSearchPath DefaultRobotSearchPath();

// A file found in the search path.
struct RobotFile {
  std::filesystem::path path;  // absolute, links resolved
  std::string display;         // the name relative to its search-path directory
  int dir = 0;                 // index of that directory in RobotSearchPath::dirs
};

// Resolves `name` as written in a scene or robot file: `package://NAME/REST`, or a relative
// path, which is taken relative to `relative_to` (a RobotFile's display directory, e.g.
// "drake_models/x/urdf"; "" = the search path's top). `what` names the reference in messages
// ("mesh", "URDF"). Throws std::invalid_argument for an absolute path, a `file://` or other URL,
// a name escaping the search path, or one no search-path directory holds.
[[nodiscard]] RobotFile ResolveRobotFile(const std::string& name, const RobotSearchPath& path,
                                         const std::string& relative_to, const std::string& what);

// Caps and defaults of robot loading. Every file is bounded so that a hostile request cannot make
// the loader use unbounded memory or time.
struct RobotDescriptionParams {
  int64_t max_urdf_bytes = int64_t{4} << 20;         // URDF text, bytes (PR2: 140 kB)
  int64_t max_description_bytes = int64_t{1} << 20;  // description JSON, bytes
  int64_t max_mesh_bytes = int64_t{32} << 20;        // one collision mesh file, bytes
  int max_mesh_triangles = 200000;                   // one collision mesh
  int max_spheres = 256;                             // collision spheres of the whole robot
  SphereCoverParams cover;  // how URDF shapes become spheres (tolerance 3 cm)
  // Acceleration limit of joints that neither the URDF nor the description limits, rad/s^2 (or
  // m/s^2 for a prismatic joint), > 0. URDF has no acceleration limit; 5 rad/s^2 is the value
  // robot drivers supply when none is known (Universal Robots' ROS 2 driver).
  double default_acceleration = 5.0;
  double point_spacing = 0.05;  // interference points along the chain, m (> 0)
};

// What to load: a URDF (text), the planning chain and optionally a description file (JSON text,
// format in robots/README.md).
struct RobotSource {
  std::string urdf_text;
  // The URDF as found in the search path; empty for an inline URDF, which may then name no file
  // at all (a mesh in it is refused: an inline URDF never makes the loader read a file).
  std::optional<RobotFile> urdf_file;
  std::string base_link;
  std::string tip_link;
  // Joint positions held fixed, rad or m: chain joints given here are folded into the chain (a
  // PR2's torso height); joints off the chain default to 0 clamped into their limits (mimic
  // joints follow their leader).
  std::map<std::string, double> held_joints;
  std::string description_text;  // "" = none
  std::string description_name;  // for messages
};

// Parses the URDF with urdfdom and builds the planning chain, its limits and its sphere cover
// (primitives and meshes covered within params.cover.tolerance, or the description's spheres).
// Throws std::invalid_argument starting with the file's name and saying what is wrong for: text
// over a size cap, malformed XML or URDF (urdfdom's own message), an unknown base or tip link,
// a tip not below the base, a chain without a movable joint or with more than kMaxDof, a
// planar, floating or mimic joint in the chain, lower > upper, a missing or non-positive
// velocity limit, a non-finite or out-of-range number, an unknown or out-of-range held joint, a
// mesh that is missing, unreadable, over a cap or outside the search path (or any mesh in an
// inline URDF), a description that is malformed or names unknown links or joints, a cover over
// the sphere cap.
[[nodiscard]] RobotDescription LoadRobotDescription(const RobotSource& source,
                                                    const RobotSearchPath& path,
                                                    const RobotDescriptionParams& params = {});

}  // namespace foresight::planning
