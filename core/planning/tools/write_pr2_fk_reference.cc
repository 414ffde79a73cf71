// Writes the forward kinematics of the compiled-in PR2 right-arm model on random configurations
// as test data (tests/planning/data/README.md describes the two files), so that a robot model
// built another way can be checked against it after this one is gone.
//
// Usage: planning_write_pr2_fk_reference <out.txt> <out.bin> [configurations = 2000]
#include <Eigen/Geometry>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "core/planning/robot_model.h"

namespace {

using foresight::planning::FkWorkspace;
using foresight::planning::kArmDof;
using foresight::planning::kNumArmFrames;
using foresight::planning::RobotModel;
using foresight::planning::RobotPlacement;

constexpr double kPi = 3.14159265358979323846;

void Put(std::ofstream& out, double v) { out.write(reinterpret_cast<const char*>(&v), sizeof v); }

int Run(int argc, char** argv) {
  if (argc < 3 || argc > 4) {
    std::fprintf(stderr, "usage: %s <out.txt> <out.bin> [configurations = 2000]\n", argv[0]);
    return 2;
  }
  const int count = argc == 4 ? std::atoi(argv[3]) : 2000;
  // The placement of scenes/pr2_two_cups.json: a turned, raised base exercises the mounting.
  RobotPlacement placement;
  placement.x = 0.897;
  placement.y = -0.549;
  placement.yaw = -2.878921;
  placement.torso = 0.237;
  const RobotModel robot(placement);

  std::ofstream txt(argv[1]);
  txt.precision(17);
  txt << "format foresight-pr2-fk-reference 1\n";
  txt << "placement " << placement.x << " " << placement.y << " " << placement.yaw << " "
      << placement.torso << "\n";
  txt << "configurations " << count << "\n";
  txt << "joints " << kArmDof;
  for (const char* name : RobotModel::joint_names()) txt << " " << name;
  txt << "\nframes " << kNumArmFrames;
  for (int f = 0; f < kNumArmFrames; ++f) txt << " " << RobotModel::frame_name(f);
  txt << "\nspheres " << robot.spheres().size() << "\n";
  for (const auto& s : robot.spheres()) {
    txt << s.name << " " << RobotModel::frame_name(s.frame) << " " << s.p_FC.x() << " "
        << s.p_FC.y() << " " << s.p_FC.z() << " " << s.radius << " " << (s.check_static ? 1 : 0)
        << "\n";
  }
  txt << "points " << robot.points().size() << "\n";
  for (const auto& p : robot.points()) {
    txt << RobotModel::frame_name(p.frame) << " " << p.p_FP.x() << " " << p.p_FP.y() << " "
        << p.p_FP.z() << "\n";
  }

  // Joint values uniform within the limits; the continuous joints over (-2 pi, 2 pi).
  std::mt19937_64 rng(2013);
  std::ofstream bin(argv[2], std::ios::binary);
  FkWorkspace ws;
  Eigen::Matrix3Xd centres(3, static_cast<Eigen::Index>(robot.spheres().size()));
  for (int i = 0; i < count; ++i) {
    Eigen::VectorXd q(kArmDof);
    for (int j = 0; j < kArmDof; ++j) {
      const double lo = RobotModel::is_continuous(j) ? -2 * kPi : robot.lower_limits()[j];
      const double hi = RobotModel::is_continuous(j) ? 2 * kPi : robot.upper_limits()[j];
      q[j] = std::uniform_real_distribution<double>(lo, hi)(rng);
    }
    robot.ForwardKinematics(q, ws);
    robot.SphereCentresW(ws, centres);
    for (int j = 0; j < kArmDof; ++j) Put(bin, q[j]);
    for (int f = 0; f < kNumArmFrames; ++f) {
      const Eigen::Quaterniond r(ws.R_WF[f]);
      for (int a = 0; a < 3; ++a) Put(bin, ws.p_WF[f][a]);
      Put(bin, r.w());
      Put(bin, r.x());
      Put(bin, r.y());
      Put(bin, r.z());
    }
    for (Eigen::Index s = 0; s < centres.cols(); ++s) {
      for (int a = 0; a < 3; ++a) Put(bin, centres(a, s));
    }
  }
  return bin && txt ? 0 : 1;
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
