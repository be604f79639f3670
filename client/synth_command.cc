#include <CLI/CLI.hpp>

#include "client/commands.h"

namespace haustra::cli {
void AddSynthCommand(CLI::App& app) {
  // placeholder: being written
  app.add_subcommand("synth", "not yet available");
}
}  // namespace haustra::cli
