// `foresight synth`.
#include "core/motion/synth.h"

#include <iostream>
#include <memory>
#include <string>

#include "client/command.h"
#include "core/motion/joint_set.h"

namespace foresight::client {

CommandRunner RegisterSynth(CLI::App& app) {
  auto out = std::make_shared<std::string>();
  auto params = std::make_shared<motion::SynthParams>();
  CLI::App* cmd = app.add_subcommand(
      "synth",
      "Write a SYNTHETIC library of human-like reaching motions (the default data for a user "
      "without "
      "recordings) in both library formats: DIR/compound (100-row compound files) and DIR/raw "
      "(timestamped files + labels.csv).");
  cmd->add_option("--out", *out, "Output directory")->required();
  cmd->add_option("--classes", params->classes, "Motion classes (goal positions on the table)")
      ->capture_default_str()
      ->check(CLI::Range(2, 32));
  cmd->add_option("--per-class", params->per_class, "Motions per class")
      ->capture_default_str()
      ->check(CLI::Range(1, 10000));
  cmd->add_option("--seed", params->seed, "Random seed (same seed, same library)")
      ->capture_default_str();
  auto keypoints = std::make_shared<motion::SynthKeypointParams>();
  auto joint_set = std::make_shared<std::string>();
  cmd->add_option("--keypoints", *joint_set,
                  "Also write DIR/keypoints: the same motions as a body tracker's keypoint "
                  "recordings of this joint set (raw layout, labels.csv naming the joint set), "
                  "rendered by the human model; `foresight train` and `foresight replay` fit "
                  "them back")
      ->check(CLI::IsMember(motion::BuiltinJointSetNames()));
  cmd->add_option("--keypoint-noise", keypoints->noise_sd,
                  "With --keypoints: sd of the Gaussian noise on every keypoint coordinate, m")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.2));
  cmd->add_option("--keypoint-dropout", keypoints->dropout,
                  "With --keypoints: probability that a keypoint is missing from a frame")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.9));
  cmd->add_option("--body-scale", keypoints->body_scale,
                  "With --keypoints: the person's size relative to the human model's")
      ->capture_default_str()
      ->check(CLI::Range(0.7, 1.4));
  return [out, params, keypoints, joint_set] {
    const motion::MotionLibrary lib = motion::SynthesizeLibrary(*params);
    motion::WriteSyntheticLibrary(lib, *out);
    std::cout << "wrote a SYNTHETIC library of " << lib.classes.size() << " classes x "
              << params->per_class << " motions (seed " << params->seed << ") to " << *out
              << "/compound and " << *out << "/raw\n";
    if (!joint_set->empty()) {
      keypoints->joint_set = *joint_set;
      keypoints->seed = params->seed;
      motion::WriteSyntheticKeypointLibrary(lib, *out, *keypoints);
      std::cout << "wrote the same motions as " << *joint_set << " keypoints (noise sd "
                << keypoints->noise_sd << " m, dropout " << keypoints->dropout << ", body scale "
                << keypoints->body_scale << ") to " << *out << "/keypoints\n";
    }
    return kExitOk;
  };
}

}  // namespace foresight::client
