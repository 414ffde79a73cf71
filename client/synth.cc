// `foresight synth`.
#include "core/motion/synth.h"

#include <iostream>
#include <memory>
#include <string>

#include "client/command.h"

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
  return [out, params] {
    const motion::MotionLibrary lib = motion::SynthesizeLibrary(*params);
    motion::WriteSyntheticLibrary(lib, *out);
    std::cout << "wrote a SYNTHETIC library of " << lib.classes.size() << " classes x "
              << params->per_class << " motions (seed " << params->seed << ") to " << *out
              << "/compound and " << *out << "/raw\n";
    return kExitOk;
  };
}

}  // namespace foresight::client
