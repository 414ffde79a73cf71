// foresight: the command-line client and offline tool.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <iostream>
#include <vector>

#include "client/command.h"

namespace foresight::client {
namespace {

int Main(int argc, char** argv) {
  CLI::App app{
      "foresight: learn human motion models and plan a robot arm around the predicted human.\n"
      "Each subcommand has its own --help."};
  app.require_subcommand(1);
  app.set_help_all_flag("--help-all", "Print the help of every subcommand");

  std::vector<CommandRegistrar> registrars = {RegisterSynth, RegisterTrain, RegisterInspect,
                                              RegisterEval, RegisterExperiment};
  registrars.push_back(RegisterBenchTick);
  registrars.push_back(RegisterRobot);
#ifdef FORESIGHT_HAVE_GRPC
  registrars.push_back(RegisterProbe);
  registrars.push_back(RegisterReplay);
#endif
  std::vector<std::pair<CLI::App*, CommandRunner>> commands;
  for (const CommandRegistrar& reg : registrars) {
    const size_t before = app.get_subcommands({}).size();
    CommandRunner run = reg(app);
    commands.emplace_back(app.get_subcommands({})[before], std::move(run));
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kExitOk : kExitUsage;
  }
  for (auto& [cmd, run] : commands) {
    if (!cmd->parsed()) continue;
    try {
      return run();
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      return kExitFailure;
    }
  }
  return kExitUsage;
}

}  // namespace
}  // namespace foresight::client

int main(int argc, char** argv) {
  // Main reports every failure itself; this catches what escapes it (e.g. writing to a closed
  // stderr) so that the process still ends with an exit code instead of std::terminate.
  try {
    return foresight::client::Main(argc, argv);
  } catch (...) {
    std::fputs("foresight: unexpected internal error\n", stderr);
    return foresight::client::kExitFailure;
  }
}
