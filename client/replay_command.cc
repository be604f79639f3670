#include <CLI/CLI.hpp>

#include "client/commands.h"

namespace haustra::cli {
void AddReplayCommand(CLI::App& app) {
  // placeholder: being written
  app.add_subcommand("replay", "not yet available");
}
}  // namespace haustra::cli
