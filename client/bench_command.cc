#include <CLI/CLI.hpp>

#include "client/commands.h"

namespace haustra::cli {
void AddBenchCommand(CLI::App& app) {
  // placeholder: being written
  app.add_subcommand("bench", "not yet available");
}
}  // namespace haustra::cli
