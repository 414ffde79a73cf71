// `foresight robot inspect`: what the planner makes of a URDF (chain, limits, sphere cover), and
// a picture of the cover.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "client/command.h"
#include "client/output.h"
#include "client/robot_path.h"
#include "core/common/xml.h"
#include "core/planning/robot_description.h"
#include "core/planning/robot_model.h"

namespace foresight::client {
namespace {

struct RobotInspectOptions {
  std::string urdf;
  std::string base;
  std::string tip;
  std::string description;
  std::vector<std::string> joints;  // NAME=VALUE
  std::vector<double> q;
  double tolerance = planning::SphereCoverParams{}.tolerance;
  std::string svg;
  std::string robot_path;
};

std::string ReadFile(const std::filesystem::path& path, const std::string& display) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(display + ": cannot read the file");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A file named on the command line: a package:// name, or a path of this machine (whose own
// directory then joins the search path, so that its relative mesh names resolve beside it).
planning::RobotFile FindFile(const std::string& name, planning::RobotSearchPath* path,
                             const std::string& what) {
  if (name.rfind("package://", 0) == 0) return planning::ResolveRobotFile(name, *path, "", what);
  const std::filesystem::path file(name);
  std::error_code ec;
  if (!std::filesystem::is_regular_file(file, ec)) {
    throw std::runtime_error(name + ": no such " + what + " file");
  }
  const std::filesystem::path dir = std::filesystem::absolute(file).parent_path();
  path->dirs.insert(path->dirs.begin(), dir);
  return planning::ResolveRobotFile(file.filename().string(), *path, "", what);
}

std::string Fixed(double v, int digits = 4) {
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

// A colour per link, far apart in hue.
std::string LinkColour(int index) {
  static const char* kPalette[] = {"#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2",
                                   "#edc948", "#b07aa1", "#ff9da7", "#9c755f", "#86bcb6",
                                   "#d37295", "#a0cbe8", "#ffbe7d", "#8cd17d", "#f1ce63"};
  return kPalette[index % (sizeof(kPalette) / sizeof(kPalette[0]))];
}

// Three orthographic views (front: x-z, side: y-z, top: x-y, in the base link's frame) of the
// arm at q: every collision sphere as a disc in its link's colour (far ones first), the chain as
// a polyline through the joint origins to the tip, the base frame's axes, a 10 cm scale bar, and
// a legend of the links with their sphere counts and worst over-approximation.
void WriteCoverSvg(const planning::RobotModel& robot, const Eigen::VectorXd& q, std::ostream& out) {
  const planning::RobotDescription& d = robot.description();
  planning::FkWorkspace ws;
  robot.ForwardKinematics(q, ws);
  Eigen::Matrix3Xd centres(3, static_cast<Eigen::Index>(d.spheres.size()));
  robot.SphereCentresW(ws, centres);
  std::vector<Eigen::Vector3d> chain;
  chain.reserve(static_cast<size_t>(robot.num_frames()) + 1);
  for (int f = 0; f < robot.num_frames(); ++f) chain.push_back(ws.p_WF[f]);
  chain.push_back(robot.TipPose(ws).translation());
  std::map<std::string, int> link_index;
  for (const planning::LinkCover& c : d.covers)
    link_index.emplace(c.link, static_cast<int>(link_index.size()));

  Eigen::AlignedBox3d box;
  for (Eigen::Index i = 0; i < centres.cols(); ++i) {
    const double r = d.spheres[static_cast<size_t>(i)].radius;
    box.extend(centres.col(i) + Eigen::Vector3d::Constant(r));
    box.extend(centres.col(i) - Eigen::Vector3d::Constant(r));
  }
  for (const Eigen::Vector3d& p : chain) box.extend(p);
  box.extend(Eigen::Vector3d::Zero());
  const Eigen::Vector3d pad = Eigen::Vector3d::Constant(0.05);
  box = Eigen::AlignedBox3d(box.min() - pad, box.max() + pad);
  const Eigen::Vector3d size = box.sizes();

  constexpr double kPanel = 300.0;  // px of the largest extent in a view
  const double scale = kPanel / std::max({size.x(), size.y(), size.z()});
  struct View {
    const char* title;
    int u, v, depth;  // axes drawn right and up, and the one looking into the picture
    double depth_sign;
  };
  const View views[] = {{"front (x right, z up)", 0, 2, 1, 1.0},
                        {"side (y right, z up)", 1, 2, 0, -1.0},
                        {"top (x right, y up)", 0, 1, 2, -1.0}};
  const double top = 90.0;
  double x0 = 20.0;
  std::vector<double> left;
  double height = 0.0;
  for (const View& v : views) {
    left.push_back(x0);
    x0 += scale * size[v.u] + 40.0;
    height = std::max(height, scale * size[v.v]);
  }
  const double width = std::max(x0, 720.0);
  const double legend_top = top + height + 50.0;
  const double total_height =
      legend_top + 24.0 + 18.0 * static_cast<double>(d.covers.size()) + 20.0;

  out << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << width << "\" height=\""
      << total_height << "\" viewBox=\"0 0 " << width << " " << total_height
      << "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  out << "<rect width=\"100%\" height=\"100%\" fill=\"#ffffff\"/>\n";
  double excess = 0.0;
  for (const planning::LinkCover& c : d.covers) excess = std::max(excess, c.excess);
  out << "<text x=\"20\" y=\"26\" font-size=\"17\" font-weight=\"bold\">"
      << common::XmlEscape(d.name) << ": " << common::XmlEscape(d.base_link) << " &#8594; "
      << common::XmlEscape(d.tip_link) << ", " << d.dof() << " DoF</text>\n";
  out << "<text x=\"20\" y=\"46\" fill=\"#444\">" << d.spheres.size()
      << " collision spheres; shapes covered within " << Fixed(d.sphere_tolerance, 3)
      << " m (worst measured " << Fixed(excess, 4) << " m); " << common::XmlEscape(d.urdf)
      << "</text>\n";
  out << "<text x=\"20\" y=\"64\" fill=\"#444\">configuration:";
  for (Eigen::Index j = 0; j < q.size(); ++j) out << " " << Fixed(q[j], 3);
  out << "</text>\n";

  for (size_t k = 0; k < 3; ++k) {
    const View& v = views[k];
    const double ox = left[k];
    const auto px = [&](const Eigen::Vector3d& p) {
      return ox + scale * (p[v.u] - box.min()[v.u]);
    };
    const auto py = [&](const Eigen::Vector3d& p) {
      return top + height - scale * (p[v.v] - box.min()[v.v]);
    };
    out << "<g>\n<rect x=\"" << ox << "\" y=\"" << top + height - scale * size[v.v] << "\" width=\""
        << scale * size[v.u] << "\" height=\"" << scale * size[v.v]
        << "\" fill=\"#f7f7f9\" stroke=\"#ccc\"/>\n";
    out << "<text x=\"" << ox << "\" y=\"" << top - 8 << "\" fill=\"#222\">" << v.title
        << "</text>\n";
    // Far spheres first, so that near ones cover them.
    std::vector<Eigen::Index> order(static_cast<size_t>(centres.cols()));
    for (Eigen::Index i = 0; i < centres.cols(); ++i) order[static_cast<size_t>(i)] = i;
    std::sort(order.begin(), order.end(), [&](Eigen::Index a, Eigen::Index b) {
      return v.depth_sign * centres(v.depth, a) > v.depth_sign * centres(v.depth, b);
    });
    for (const Eigen::Index i : order) {
      const planning::CollisionSphere& s = d.spheres[static_cast<size_t>(i)];
      const Eigen::Vector3d c = centres.col(i);
      out << "<circle cx=\"" << Fixed(px(c), 1) << "\" cy=\"" << Fixed(py(c), 1) << "\" r=\""
          << Fixed(scale * s.radius, 1) << "\" fill=\"" << LinkColour(link_index[s.link])
          << "\" fill-opacity=\"0.55\" stroke=\"#333\" stroke-opacity=\"0.35\"><title>"
          << common::XmlEscape(s.name) << " (" << common::XmlEscape(s.link) << "), r "
          << Fixed(s.radius, 3) << " m</title></circle>\n";
    }
    out << "<polyline fill=\"none\" stroke=\"#111\" stroke-width=\"2\" points=\"";
    for (const Eigen::Vector3d& p : chain) out << Fixed(px(p), 1) << "," << Fixed(py(p), 1) << " ";
    out << "\"/>\n";
    for (size_t i = 0; i < chain.size(); ++i) {
      out << "<circle cx=\"" << Fixed(px(chain[i]), 1) << "\" cy=\"" << Fixed(py(chain[i]), 1)
          << "\" r=\"" << (i + 1 == chain.size() ? 4 : 3) << "\" fill=\""
          << (i + 1 == chain.size() ? "#d62728" : "#111") << "\"/>\n";
    }
    // Base frame axes, 10 cm long: x red, y green, z blue.
    const Eigen::Vector3d o = robot.X_WB().translation();
    const char* colours[] = {"#d62728", "#2ca02c", "#1f77b4"};
    for (int a = 0; a < 3; ++a) {
      const Eigen::Vector3d e = o + 0.1 * robot.X_WB().linear().col(a);
      if (a == v.depth) continue;
      out << "<line x1=\"" << Fixed(px(o), 1) << "\" y1=\"" << Fixed(py(o), 1) << "\" x2=\""
          << Fixed(px(e), 1) << "\" y2=\"" << Fixed(py(e), 1) << "\" stroke=\"" << colours[a]
          << "\" stroke-width=\"2\"/>\n";
    }
    out << "</g>\n";
  }
  // Scale bar under the first view.
  out << "<line x1=\"20\" y1=\"" << top + height + 20 << "\" x2=\"" << 20 + 0.1 * scale
      << "\" y2=\"" << top + height + 20 << "\" stroke=\"#111\" stroke-width=\"3\"/>\n";
  out << "<text x=\"" << 26 + 0.1 * scale << "\" y=\"" << top + height + 24 << "\">10 cm</text>\n";
  // Legend.
  out << "<text x=\"20\" y=\"" << legend_top
      << "\" font-weight=\"bold\">link</text><text x=\"260\" "
      << "y=\"" << legend_top << "\" font-weight=\"bold\">spheres</text><text x=\"340\" y=\""
      << legend_top << "\" font-weight=\"bold\">from</text><text x=\"440\" y=\"" << legend_top
      << "\" font-weight=\"bold\">worst over-approximation</text>\n";
  double y = legend_top + 20.0;
  for (const planning::LinkCover& c : d.covers) {
    out << "<rect x=\"20\" y=\"" << y - 10 << "\" width=\"12\" height=\"12\" fill=\""
        << LinkColour(link_index[c.link]) << "\" fill-opacity=\"0.7\"/>";
    out << "<text x=\"38\" y=\"" << y << "\">" << common::XmlEscape(c.link)
        << "</text><text x=\"260\" y=\"" << y << "\">" << c.spheres << "</text><text x=\"340\" y=\""
        << y << "\">" << common::XmlEscape(c.source) << "</text><text x=\"440\" y=\"" << y << "\">"
        << Fixed(c.excess, 4) << " m</text>\n";
    y += 18.0;
  }
  out << "</svg>\n";
}

int RunRobotInspect(const RobotInspectOptions& o) {
  planning::RobotLoadOptions loading = RobotLoading(o.robot_path);
  planning::RobotSource source;
  source.urdf_file = FindFile(o.urdf, &loading.search_path, "URDF");
  source.urdf_text = ReadFile(source.urdf_file->path, source.urdf_file->display);
  source.base_link = o.base;
  source.tip_link = o.tip;
  for (const std::string& j : o.joints) {
    const size_t eq = j.find('=');
    char* end = nullptr;
    const double v = eq == std::string::npos ? 0.0 : std::strtod(j.c_str() + eq + 1, &end);
    if (eq == std::string::npos || eq == 0 || end == j.c_str() + eq + 1 || *end != '\0') {
      throw std::runtime_error("--joint " + j + ": expected NAME=VALUE (rad or m)");
    }
    source.held_joints[j.substr(0, eq)] = v;
  }
  if (!o.description.empty()) {
    const planning::RobotFile d =
        FindFile(o.description, &loading.search_path, "robot description");
    source.description_text = ReadFile(d.path, d.display);
    source.description_name = d.display;
  }
  loading.params.cover.tolerance = o.tolerance;
  auto description = std::make_shared<const planning::RobotDescription>(
      planning::LoadRobotDescription(source, loading.search_path, loading.params));
  const planning::RobotModel robot(description, Eigen::Isometry3d::Identity());
  const planning::RobotDescription& d = *description;

  std::cout << "robot: " << d.name << " (" << d.urdf << ")\n";
  std::cout << "chain: " << d.base_link << " -> " << d.tip_link << ", " << d.dof() << " DoF\n";
  std::cout << "joints:\n";
  std::cout << "  #  " << std::left << std::setw(26) << "name" << std::setw(11) << "type"
            << std::right << std::setw(10) << "lower" << std::setw(10) << "upper" << std::setw(10)
            << "velocity" << std::setw(14) << "acceleration"
            << "  " << std::setw(8) << "effort"
            << "\n";
  for (int j = 0; j < d.dof(); ++j) {
    const planning::JointInfo& info = d.joints[static_cast<size_t>(j)];
    std::cout << "  " << std::left << std::setw(3) << j << std::setw(26) << info.name
              << std::setw(11) << planning::ToString(info.type) << std::right << std::setw(10)
              << Fixed(info.lower) << std::setw(10) << Fixed(info.upper) << std::setw(10)
              << Fixed(info.velocity, 3) << std::setw(8) << Fixed(info.acceleration, 2) << " ("
              << std::left << std::setw(11) << (info.acceleration_source + ")") << std::right
              << std::setw(6) << Fixed(info.effort, 1) << "\n";
  }
  std::cout << "  (rad, rad/s, rad/s^2; m, m/s, m/s^2 for prismatic joints; acceleration from the "
               "URDF's drake:acceleration, the description, or the default "
            << Fixed(d.default_acceleration, 1) << ")\n";
  if (!d.held_joints.empty()) {
    std::cout << "held joints:";
    for (const auto& [name, value] : d.held_joints) std::cout << " " << name << "=" << Fixed(value);
    std::cout << "\n";
  }
  double excess = 0.0;
  for (const planning::LinkCover& c : d.covers) excess = std::max(excess, c.excess);
  std::cout << "sphere cover: " << d.spheres.size() << " spheres on " << d.covers.size()
            << " links, shapes covered within " << Fixed(d.sphere_tolerance, 3)
            << " m (worst over-approximation measured: " << Fixed(excess, 4) << " m); "
            << d.points.size() << " interference points\n";
  std::cout << "  " << std::left << std::setw(30) << "link" << std::right << std::setw(8)
            << "spheres" << std::setw(8) << "shapes"
            << "  " << std::left << std::setw(12) << "from"
            << "worst over-approximation\n";
  for (const planning::LinkCover& c : d.covers) {
    std::cout << "  " << std::left << std::setw(30) << c.link << std::right << std::setw(8)
              << c.spheres << std::setw(8) << c.shapes << "  " << std::left << std::setw(12)
              << c.source << Fixed(c.excess, 4) << " m\n";
  }
  // The picture: at --q, else every joint at 0 within its limits.
  Eigen::VectorXd q(d.dof());
  if (!o.q.empty()) {
    if (static_cast<int>(o.q.size()) != d.dof()) {
      throw std::runtime_error("--q: expected " + std::to_string(d.dof()) + " values, got " +
                               std::to_string(o.q.size()));
    }
    for (int j = 0; j < d.dof(); ++j) q[j] = o.q[static_cast<size_t>(j)];
  } else {
    for (int j = 0; j < d.dof(); ++j) {
      q[j] = std::clamp(0.0, robot.lower_limits()[j], robot.upper_limits()[j]);
    }
  }
  const std::string svg = o.svg.empty() ? d.name + "-cover.svg" : o.svg;
  WriteOutputFile(svg, [&](std::ostream& s) { WriteCoverSvg(robot, q, s); });
  std::cout << "picture of the cover: " << svg << "\n";
  return kExitOk;
}

}  // namespace

CommandRunner RegisterRobot(CLI::App& app) {
  auto o = std::make_shared<RobotInspectOptions>();
  CLI::App* robot =
      app.add_subcommand("robot", "Robot descriptions (URDF) as the planner sees them.");
  robot->require_subcommand(1);
  CLI::App* cmd = robot->add_subcommand(
      "inspect",
      "Load a URDF's planning chain from --base to --tip as a session would: print its DoF, "
      "joints and limits (position, velocity, acceleration with where each came from, effort), "
      "the joints held still, and the sphere cover of its collision geometry per link (count, "
      "worst over-approximation of the shape); write an SVG picture of the cover (three views "
      "of the arm at --q, else at zero within its limits). A bad file exits 1 with the file "
      "and the reason.");
  cmd->add_option("urdf", o->urdf, "URDF: a package://NAME/... name or a file path")->required();
  cmd->add_option("--base", o->base, "Base link of the planning chain")->required();
  cmd->add_option("--tip", o->tip, "Tip link of the planning chain (the tool)")->required();
  cmd->add_option("--description", o->description,
                  "Robot description JSON (robots/README.md): spheres, limits, interference "
                  "points; a package:// name or a file path");
  cmd->add_option("--joint", o->joints,
                  "NAME=VALUE: hold a joint still (rad or m), e.g. a torso; repeatable");
  cmd->add_option("--q", o->q, "Joint values of the picture, one per chain joint")->expected(-1);
  cmd->add_option("--tolerance", o->tolerance, "Largest over-approximation of a covered shape, m")
      ->capture_default_str()
      ->check(CLI::Range(1e-4, 1.0));
  cmd->add_option("--svg", o->svg, "Picture to write (default: <robot name>-cover.svg)");
  AddRobotPathOption(cmd, &o->robot_path);
  return [o] { return RunRobotInspect(*o); };
}

}  // namespace foresight::client
