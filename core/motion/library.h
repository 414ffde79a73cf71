#pragma once

#include <array>
#include <string>
#include <string_view>
#include <vector>

#include "core/motion/joint_set.h"
#include "core/motion/keypoint_fit.h"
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
  // How raw keypoint recordings are fitted to postures (see LoadKeypointFile).
  KeypointFitParams keypoint_fit;
};

// Why the postures q (rows = the kHumanDof DoF, cols = postures; m, rad) are physically
// implausible under the human model's joint ranges (reference/models.md: pelvis x/y within
// +-10 m, z within +-2.5 m, rArmTrans within +-0.5 m, angles within four turns), or that they are
// denormal; empty when plausible. Every input path bounds magnitudes with it: values far outside
// these ranges overflow the GMM's squared distances. Requires q.rows() == kHumanDof.
[[nodiscard]] std::string ImplausibleReason(const Eigen::Ref<const Eigen::MatrixXd>& q);

// Largest |time| of a posture in a training library, s (about 116 days): far beyond any
// recording, and small enough that the phase normalisation cannot overflow.
inline constexpr double kMaxLibraryTime = 1e7;

// A trajectory the loader left out, and why.
struct SkippedTrajectory {
  std::string file;
  int trajectory = 0;  // 0-based position in its file
  int first_line = 0;  // 1-based line of its first row
  std::string reason;
};

// How a raw keypoint recording was fitted to postures.
struct KeypointFileFit {
  std::string file;
  std::string joint_set;
  int frames = 0;              // rows of the recording
  int fitted = 0;              // rows fitted (the others are left out of the trajectory)
  double residual_mean = 0.0;  // m, over the fitted rows
  double body_scale = 1.0;     // the person's size the fit settled on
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
  // The keypoint recordings among the motions, and how each was fitted.
  std::vector<KeypointFileFit> keypoint_fits;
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
// columns, wrong column count, non-numeric or non-finite value, a time beyond
// +-kMaxLibraryTime or going backwards, fewer than 2 frames).
Trajectory LoadRawFile(const std::string& path, const LibraryLoadOptions& options);

// A raw recording of a body tracker's keypoints: t (s), then per joint of a joint set the four
// columns KeypointColumnNames() names; other columns are ignored.
struct KeypointRecording {
  JointSet joints;
  Eigen::VectorXd time;  // s, non-decreasing
  std::vector<KeypointFrame> frames;
  std::string source;  // the file's name
};

// The columns of joint `joint` in a keypoint recording: "<joint>_x", "<joint>_y", "<joint>_z"
// (m) and "<joint>_confidence" ([0, 1], 0 = not seen).
[[nodiscard]] std::array<std::string, 4> KeypointColumnNames(const std::string& joint);

// Whether the header line of a raw recording (comma-separated names) holds keypoint columns
// rather than the 12 DoF.
[[nodiscard]] bool IsKeypointHeader(std::string_view header);

// Reads a keypoint recording of `joints`, or (nullptr) of the built-in joint set whose joints
// the header's keypoint columns are. Throws std::invalid_argument naming file, line and column
// for a malformed file: no 't', a joint of the set without its four columns, keypoint columns
// of a joint the set does not have, no built-in set matching, wrong column count, a value that
// is not a finite number, a coordinate beyond kMaxKeypointCoordinate, a confidence outside
// [0, 1], time going backwards, fewer than 2 frames.
[[nodiscard]] KeypointRecording LoadKeypointFile(const std::string& path,
                                                 const JointSet* joints = nullptr);

// `recording` in the layout LoadKeypointFile reads (a header with t, then the four columns of
// every joint; t and coordinates %.6f, confidences %.3g).
[[nodiscard]] std::string KeypointFileText(const KeypointRecording& recording);

// The postures of a keypoint recording: every frame fitted in order by one KeypointFitter
// (frames it refuses are left out), unwrapped as the options say; `report` (optional) receives
// how the fit went. Throws std::invalid_argument naming the file when fewer than 2 frames fit.
[[nodiscard]] Trajectory FitKeypointRecording(const KeypointRecording& recording,
                                              const HumanModel& model,
                                              const LibraryLoadOptions& options,
                                              KeypointFileFit* report = nullptr);

// Reads a library directory in either layout:
//  - compound: compound_0.csv, compound_1.csv, ... (class k = compound_k);
//  - raw: labels.csv ("motion_id,class,...,file" header) and the motion files it lists, each
//    with the 12 DoF or a body tracker's keypoints (LoadKeypointFile), fitted by
//    FitKeypointRecording; an optional joint_set column names the keypoints' joint set (a
//    built-in set, or a joint-map file in the directory, LoadJointMapFile), else it is the
//    built-in one the file's columns match.
// Throws std::invalid_argument when the directory holds neither layout or a file is malformed.
MotionLibrary LoadLibrary(const std::string& dir, const LibraryLoadOptions& options = {});

}  // namespace foresight::motion
