// billetmark: detection, relocalization and marking of surface flaws on moving steel billets.
#include <CLI/CLI.hpp>
#include <iostream>
#include <map>

#include "cli_error.hpp"
#include "commands.hpp"
#include "scenarios/config_error.hpp"
#include "scenarios/pipeline_config.hpp"

int main(int argc, char** argv) {
  using namespace billetmark::app;
  CLI::App app{
      "Billetmark: finds magnetic-particle flaw indications on moving steel billets, relocalizes\n"
      "them with a 3D camera after cleaning and has a manipulator chalk-mark them."};
  app.set_version_flag("--version", std::string("billetmark ") + BILLETMARK_VERSION);
  app.require_subcommand(1);
  std::map<CLI::App*, Command> commands;
  auto add = [&](const char* name, const char* help, Command (*make)(CLI::App&)) {
    CLI::App* sub = app.add_subcommand(name, help);
    commands[sub] = make(*sub);
  };
  add("calibrate", "Solve the 3D camera -> manipulator transform from point pairs (Eqs. 7-10)",
      addCalibrateCommand);
  add("locate", "Relocalize a flaw start in a 3D camera frame (Fig. 6, Eqs. 4-5)", addLocateCommand);
  add("detect", "Find flaws in recorded MT frames of one face, with overlays (Section 4.1)",
      addDetectCommand);
  add("run", "Run the line in the twin on a scenario: report.json, flaws.csv, plots", addRunCommand);
  add("fig9", "The paper's Fig. 9: deviation with and without 3D relocalization, same seeds",
      addFig9Command);
  add("sweep", "Deviation and coverage against one scenario parameter, per mode (--shard i/N)",
      addSweepCommand);
  add("merge", "Combine the shards of a sweep into what one machine would have written",
      addMergeCommand);
  add("line", "Run the line controller on the plant's devices (a site file), until stopped", addLineCommand);
  add("marks", "Find the static calibration's chalk marks in a 2D camera's frames (before, after): their x_2d",
      addMarksCommand);
  add("replay", "Play a session recorded by `run --record` back to the controller; compare what it did",
      addReplayCommand);
  add("sim", "Write the twin's frames, cloud and VTK scene at one moment of a scenario", addSimCommand);
  add("synth-cloud", "Write a synthetic 3D camera frame of a billet at a chosen pose",
      addSynthCloudCommand);
  add("devices", "Check a site file's plant devices: open each, ask it once, say what came back",
      addDevicesCommand);
  CLI::App* config = app.add_subcommand(
      "config", "Print the relocalization parameters with their defaults (YAML for --config)");
  commands[config] = [] {
    std::cout << billetmark::scenarios::defaultRelocalizationConfigYaml();
    return 0;
  };
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version print and succeed; a bad command line is one line, as every error.
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << "billetmark: error: " << e.what() << " (see --help)\n";
    return e.get_exit_code();
  }
  try {
    for (auto& [sub, run] : commands)
      if (sub->parsed()) return run();
  } catch (const CliError& e) {
    std::cerr << "billetmark: error: " << e.what() << "\n";
    return 1;
  } catch (const billetmark::scenarios::ConfigError& e) {
    std::cerr << "billetmark: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "billetmark: internal error: " << e.what() << "\n";
    return 70;
  }
  return 1;
}
