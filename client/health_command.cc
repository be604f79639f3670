#include <CLI/CLI.hpp>

#include "client/commands.h"

namespace haustra::cli {
void AddHealthCommand(CLI::App& app) {
  // placeholder: being written
  app.add_subcommand("health", "not yet available");
}
}  // namespace haustra::cli
