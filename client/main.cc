// haustra: the command-line client. Each subcommand lives in its own *_command.cc.
#include <CLI/CLI.hpp>

#include "client/commands.h"

int main(int argc, char** argv) {
  CLI::App app{"haustra: local 3D colon structure from capsule endoscopy video"};
  app.require_subcommand(1);
  haustra::cli::AddSynthCommand(app);
  haustra::cli::AddEvalCommand(app);
  haustra::cli::AddReplayCommand(app);
  haustra::cli::AddBenchCommand(app);
  haustra::cli::AddHealthCommand(app);
  haustra::cli::AddCalibrateCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  return 0;
}
