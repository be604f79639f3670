#include <CLI/CLI.hpp>

#include "client/commands.h"

namespace haustra::cli {
void AddEvalCommand(CLI::App& app) {
  // placeholder: being written
  app.add_subcommand("eval", "not yet available");
}
}  // namespace haustra::cli
