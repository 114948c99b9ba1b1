#pragma once
// The subcommands of `billetmark`. Each registers its options on the CLI11 app and returns the
// function to run when chosen; the function returns the process exit code or throws CliError.

#include <CLI/CLI.hpp>
#include <functional>

namespace billetmark::app {

using Command = std::function<int()>;

Command addCalibrateCommand(CLI::App& app);
Command addDetectCommand(CLI::App& app);
Command addRunCommand(CLI::App& app);
Command addFig9Command(CLI::App& app);
Command addSweepCommand(CLI::App& app);
Command addMergeCommand(CLI::App& app);
Command addSimCommand(CLI::App& app);
Command addLocateCommand(CLI::App& app);
Command addSynthCloudCommand(CLI::App& app);
Command addDevicesCommand(CLI::App& app);
Command addReplayCommand(CLI::App& app);
Command addLineCommand(CLI::App& app);
Command addMarksCommand(CLI::App& app);

}  // namespace billetmark::app
