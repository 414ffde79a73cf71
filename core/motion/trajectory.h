#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <string_view>
#include <vector>

namespace foresight::motion {

// The 12 degrees of freedom of the human model, in the order every library file, model bundle
// and API message uses. Translations in metres, rotations in radians.
inline constexpr int kHumanDof = 12;

enum class HumanDof : int {
  kPelvisTransX = 0,
  kPelvisTransY,
  kPelvisTransZ,
  kPelvisRotZ,
  kTorsoX,
  kTorsoY,
  kTorsoZ,
  kShoulderX,
  kShoulderZ,
  kShoulderY,
  kArmTrans,
  kElbowZ,
};

// Names as they appear in the headers of raw recordings (e.g. "rShoulderX").
const std::array<std::string_view, kHumanDof>& HumanDofNames();

// The names of `dofs` joined by ", " ("DoF <i>" for an index outside [0, kHumanDof)).
std::string JoinDofNames(const std::vector<int>& dofs);

// True for the revolute DoFs (angles that may wrap at +-pi and are unwrapped on load).
bool IsAngleDof(int dof);

// One recorded or generated human motion: postures sampled at increasing times.
struct Trajectory {
  // Sample times, size = number of postures, non-decreasing. Seconds for timed recordings; the
  // sample index (0, 1, 2, ...) for index-only libraries (see `timed`).
  Eigen::VectorXd time;
  // Postures, rows = kHumanDof, cols = samples.
  Eigen::MatrixXd q;
  // True when `time` is in seconds, false when it is only a sample index.
  bool timed = false;
  // Where it came from, for messages: "compound_3.csv trajectory 7" or "motion_012.csv".
  std::string source;

  int size() const { return static_cast<int>(q.cols()); }
  // time.back() - time.front(), in the unit of `time`.
  double duration() const { return time.size() ? time(time.size() - 1) - time(0) : 0.0; }
};

// Resamples `in` to `samples` postures evenly spaced over its time span, by linear interpolation
// (the rows of an index-only trajectory keep an index time 0..samples-1 scaled to the old span).
// Throws std::invalid_argument for fewer than 2 samples in or out.
Trajectory ResampleUniform(const Trajectory& in, int samples);

// Unwraps the angle DoFs along the trajectory in place (removes +-2pi jumps between consecutive
// postures), as numpy.unwrap does; q: rows = DoF in kHumanDof order, cols = postures.
void UnwrapAngles(Eigen::MatrixXd* q);

// Unwraps a stream of postures one at a time, exactly as UnwrapAngles unwraps a whole trajectory
// (UnwrapAngles is built on it): each angle DoF is moved by the multiple of 2 pi that keeps its
// jump from the previous accepted posture within pi; the first posture is kept as it is. For a
// live stream (a planning session, one per tracked person): Unwrap a posture, and Accept it once
// its consumer took it, so a refused posture is never the reference of the next.
class AngleUnwrapper {
 public:
  // The posture q (rows = DoF in kHumanDof order; m, rad) unwrapped against the last accepted
  // one; valid until the next call. A posture of another size than the last accepted one is
  // returned as it is (nothing to unwrap against). Allocates nothing once sized.
  const Eigen::VectorXd& Unwrap(const Eigen::Ref<const Eigen::VectorXd>& q);
  // The posture of the last Unwrap call becomes the reference of the next.
  void Accept();
  // Forgets the reference: the next posture is kept as it is.
  void Reset();

 private:
  Eigen::VectorXd unwrapped_;        // the last Unwrap's result
  Eigen::VectorXd offset_;           // the last Unwrap's offsets, rad (multiples of 2 pi)
  Eigen::VectorXd accepted_;         // the reference posture, unwrapped
  Eigen::VectorXd accepted_offset_;  // its offsets
  bool has_accepted_ = false;
};

}  // namespace foresight::motion
