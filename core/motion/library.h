#pragma once

#include <string>
#include <vector>

#include "core/motion/trajectory.h"

namespace foresight::motion {

// Options for reading a motion library from disk.
struct LibraryLoadOptions {
  // Postures per trajectory in the 13-column compound files (index 0..rows-1, then 12 DoF).
  int rows_per_trajectory = 100;
  // A trajectory whose values are physically implausible (denormal numbers, positions or
  // prismatic offsets outside the human model's joint range) is reported and skipped; with this
  // set, it makes the whole load fail instead.
  bool refuse_corrupt = false;
  // Unwrap the angle DoFs along every trajectory (real recordings wrap at +-pi).
  bool unwrap_angles = true;
};

// Why the postures q (rows = the kHumanDof DoF, cols = postures; m, rad) are physically
// implausible under the human model's joint ranges (reference/models.md: pelvis x/y within
// +-10 m, z within +-2.5 m, rArmTrans within +-0.5 m, angles within four turns), or that they are
// denormal; empty when plausible. Every input path bounds magnitudes with it: values far outside
// these ranges overflow the GMM's squared distances. Requires q.rows() == kHumanDof.
[[nodiscard]] std::string ImplausibleReason(const Eigen::Ref<const Eigen::MatrixXd>& q);

// A trajectory the loader left out, and why.
struct SkippedTrajectory {
  std::string file;
  int trajectory = 0;  // 0-based position in its file
  int first_line = 0;  // 1-based line of its first row
  std::string reason;
};

// One motion class: its name and trajectories.
struct MotionClass {
  std::string name;
  std::vector<Trajectory> trajectories;
};

// A labelled set of human motions, one entry per class.
struct MotionLibrary {
  std::vector<MotionClass> classes;
  std::vector<SkippedTrajectory> skipped;
  // True when the library was produced by `foresight synth` (a SYNTHETIC marker file is present).
  bool synthetic = false;
  // The directory it was read from.
  std::string path;

  int total_trajectories() const;
};

// Reads one compound file: rows of "index,q1..q12", index restarting at 0 every
// `rows_per_trajectory` rows. Trajectories are index-timed (Trajectory::timed == false).
// Throws std::invalid_argument naming file, line and column for a malformed file (wrong column
// count, non-numeric or non-finite value, index not counting 0..rows-1, truncated trajectory).
// Implausible trajectories are appended to `skipped` (or throw, with refuse_corrupt).
std::vector<Trajectory> LoadCompoundFile(const std::string& path, const LibraryLoadOptions& options,
                                         std::vector<SkippedTrajectory>* skipped);

// Reads one raw timestamped recording: a header "t,dt,<DoF names...>" naming at least the 12 DoF
// of HumanDofNames() (extra columns are ignored), then one row per frame with t in seconds.
// Throws std::invalid_argument naming file, line and column for a malformed file (missing DoF
// columns, wrong column count, non-numeric or non-finite value, time going backwards, fewer than
// 2 frames).
Trajectory LoadRawFile(const std::string& path, const LibraryLoadOptions& options);

// Reads a library directory in either layout:
//  - compound: compound_0.csv, compound_1.csv, ... (class k = compound_k);
//  - raw: labels.csv ("motion_id,class,...,file" header) and the motion files it lists.
// Throws std::invalid_argument when the directory holds neither layout or a file is malformed.
MotionLibrary LoadLibrary(const std::string& dir, const LibraryLoadOptions& options = {});

}  // namespace foresight::motion
