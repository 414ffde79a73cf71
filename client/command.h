#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <stdexcept>
#include <string>

namespace foresight::client {

// Exit codes shared by every subcommand.
inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;  // bad input data or a failed operation (message on stderr)
inline constexpr int kExitUsage = 2;    // bad command line (CLI11's own)
inline constexpr int kExitUnavailable = 3;  // RPC: server unreachable or UNAVAILABLE after retries
inline constexpr int kExitServerError =
    4;  // RPC: the server refused or ended the call with an error

// A subcommand adds itself to `app` and returns the function that runs it once parsed. The
// function's exceptions become a one-line "error: ..." and kExitFailure.
using CommandRunner = std::function<int()>;
using CommandRegistrar = std::function<CommandRunner(CLI::App& app)>;

// Registrars of the offline commands (train.cc, inspect.cc, synth.cc) and of later ones.
CommandRunner RegisterTrain(CLI::App& app);
CommandRunner RegisterInspect(CLI::App& app);
CommandRunner RegisterSynth(CLI::App& app);
// RPC commands (probe.cc), built with FORESIGHT_BUILD_SERVER (FORESIGHT_HAVE_GRPC defined).
CommandRunner RegisterProbe(CLI::App& app);
CommandRunner RegisterReplay(CLI::App& app);  // replay.cc: `replay`
CommandRunner RegisterEval(CLI::App& app);    // eval.cc: `eval loo`, `eval holdout`
CommandRunner RegisterExperiment(
    CLI::App& app);  // experiment.cc: `experiment interference`, `experiment switch`
CommandRunner RegisterBenchTick(CLI::App& app);  // bench_tick.cc: `bench tick`
CommandRunner RegisterRobot(CLI::App& app);      // robot.cc: `robot inspect`

}  // namespace foresight::client
