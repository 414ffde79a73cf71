#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "core/motion/keypoint_fit.h"
#include "core/motion/library.h"
#include "core/motion/trajectory.h"

namespace foresight::motion {

// Parameters of the synthetic reaching-motion generator behind `foresight synth`. One person
// (the 12-DoF human model, default HumanModelParams) reaches with the right hand from a rest
// posture to one of `classes` goal positions on a table in front of them. Positions are in the
// recording frame of the real data (mainprice2013): z up, the person standing near (-0.17,
// -1.82) facing yaw ~1.33 rad. Lengths in m, angles in rad, times in s.
struct SynthParams {
  int classes = 8;                // number of goal positions (motion classes), 2..64
  int per_class = 25;             // motions per class, >= 1
  std::uint64_t seed = 1;         // seed of the one std::mt19937_64 behind every random draw
  double frame_rate_hz = 50.0;    // mean frame save rate (recordings: ~21 ms, some shorter)
  double frame_jitter_s = 0.005;  // sd of a saved frame interval around 1 / frame_rate_hz, s
  double sensor_rate_hz = 25.0;   // skeleton update rate; frames in between repeat the last one
  bool sensor_hold = true;        // repeat the last skeleton between updates (false: fresh frames)
  double min_duration_s = 1.2;    // shortest motion (rest prefix included), s
  double max_duration_s = 3.1;    // longest motion, s
  double median_duration_s = 1.55;  // median of the log-normal motion duration, s
  double duration_log_sd = 0.14;    // sd of log(duration)
  double slow_fraction = 0.03;      // share of hesitant motions, duration uniform in [2.2, max], s
  double max_rest_prefix_s = 0.06;  // rest before the motion starts, uniform in [0, this], s
  double min_peak_share = 0.2;      // the speed peaks at a uniform share in [min, max] of the
  double max_peak_share = 0.4;      // movement; it ends, like the recordings, still moving
  double table_height = 0.57;       // goal (hand-tip) height, m: the real final fingertip heights
  double reach_near = 0.50;         // nearest goal row, m ahead of the nominal rest pelvis
  double reach_far = 0.85;          // farthest goal row, m ahead of the nominal rest pelvis
  double reach_right = -0.50;       // rightmost goal column, m left of the nominal rest pelvis
  double reach_left = 0.30;         // leftmost goal column, m left of the nominal rest pelvis
  double goal_jitter = 0.02;        // sd of a motion's goal around its class goal on the table, m
  double noise_scale = 1.0;         // multiplies sensor_noise_sd (0 = noise-free)
  // Rest posture distribution, per DoF in HumanDof order (m, rad): independent normals (clamped
  // to SynthDofRanges()), identical for every class. TorsoZ follows TorsoX * TorsoY, as in the
  // recordings.
  std::array<double, kHumanDof> rest_mean = {-0.17, -1.82, 0.762, 1.33,  0.065, -0.01,
                                             0.0,   1.39,  -0.10, -0.27, 0.107, 0.35};
  std::array<double, kHumanDof> rest_sd = {0.03, 0.05, 0.008, 0.07, 0.025, 0.022,
                                           0.0,  0.04, 0.06,  0.18, 0.013, 0.09};
  // Sensor noise sd per DoF (m, rad), temporally correlated between skeleton updates.
  std::array<double, kHumanDof> sensor_noise_sd = {0.003,  0.003, 0.0015, 0.008, 0.004, 0.004,
                                                   0.0005, 0.008, 0.01,   0.025, 0.003, 0.014};
};

// Per-DoF [low, high] bounds every synthetic posture stays within (m, rad, HumanDof order): the
// ranges of the real iros8 library, rounded outward; rArmTrans is held to 0.07..0.13.
[[nodiscard]] const std::array<std::pair<double, double>, kHumanDof>& SynthDofRanges();

// World (recording-frame) hand-tip goal of every class, in class order: a grid of rows
// (reach_near..reach_far ahead of the nominal rest pelvis) x columns (reach_right..reach_left)
// at table_height. Throws std::invalid_argument for invalid params (see SynthesizeLibrary).
[[nodiscard]] std::vector<Eigen::Vector3d> SynthGoals(const SynthParams& params);

// Generates the library: classes "class_<k>", each with per_class timed trajectories (time in s
// from 0; frames at ~frame_rate_hz), source "motion_<id>.csv" with id = k * per_class + j,
// synthetic = true and path = "synthetic: " + DescribeSynthParams(params) (the origin the
// SYNTHETIC marker repeats). Deterministic for a given params (seed included). Throws
// std::invalid_argument naming the field for invalid params (counts out of range, non-positive
// rates, durations not 0 < min <= median <= max, a table area the arm cannot reach).
[[nodiscard]] MotionLibrary SynthesizeLibrary(const SynthParams& params);

// Writes `library` into `dir` in both library layouts, each loadable by LoadLibrary:
//  - dir/raw: motion_<id>.csv (id counting from 0 over the classes in order, at least 3 digits;
//    header "t,dt,<HumanDofNames()>", t in s from the start, dt in s since the previous frame)
//    and labels.csv ("motion_id,class,traj_in_class,n_frames,duration_s,file");
//  - dir/compound: compound_<k>.csv, every trajectory resampled to 100 rows, 13 columns (index
//    0..99, then the 12 DoF), no header, values printed %.9g.
// Both get a SYNTHETIC marker file saying the data are generated, with the library's origin
// (for a SynthesizeLibrary result: the seed and every parameter). Each layout is written into a
// temporary sibling directory and renamed into place, so a failure leaves any previous library
// untouched; an existing dir/raw or dir/compound is replaced only if it holds a SYNTHETIC marker.
// Throws std::runtime_error naming the path on any I/O failure or a non-synthetic existing
// directory, and std::invalid_argument for a library with no class, an empty class, or a
// trajectory with fewer than 2 frames or not kHumanDof rows.
void WriteSyntheticLibrary(const MotionLibrary& library, const std::string& dir);

// How WriteSyntheticKeypointLibrary renders motions as a body tracker's keypoints.
struct SynthKeypointParams {
  std::string joint_set = "azure_kinect";  // a built-in joint set
  double noise_sd = 0.0;                   // m, on every coordinate (PerturbKeypoints)
  double dropout = 0.0;                    // probability that a keypoint is missing, [0, 1]
  double body_scale = 1.0;                 // the person's size relative to the model's
  std::uint64_t seed = 1;                  // seed of the noise and dropout draws
};

// Writes dir/keypoints: the raw layout (labels.csv with a joint_set column, one motion file per
// trajectory) with the motions as keypoint recordings (LoadKeypointFile) of the joint set,
// rendered by the human model's forward kinematics and perturbed as `params` say, and a
// SYNTHETIC marker; LoadLibrary fits them back. Written and replaced as WriteSyntheticLibrary
// writes its layouts. Throws as WriteSyntheticLibrary, and std::invalid_argument for an unknown
// joint set, a noise or dropout PerturbKeypoints refuses, or a body scale outside the fit's range.
void WriteSyntheticKeypointLibrary(const MotionLibrary& library, const std::string& dir,
                                   const SynthKeypointParams& params = {});

// The seed and every field of `params` as "key=value" items separated by spaces.
[[nodiscard]] std::string DescribeSynthParams(const SynthParams& params);

}  // namespace foresight::motion
