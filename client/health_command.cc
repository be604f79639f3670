// haustra health --server HOST:PORT: exit 0 when the server reports SERVING (grpc.health.v1).
#include <CLI/CLI.hpp>

#include "client/commands.h"
#include "client/credentials_flags.h"
#include "client/net_commands.h"

namespace haustra::cli {

void AddHealthCommand(CLI::App& app) {
  auto args = std::make_shared<client::HealthArgs>();
  CLI::App* cmd = app.add_subcommand(
      "health", "exit 0 when the server reports SERVING (for container health checks)");
  cmd->add_option("--server", args->server, "HOST:PORT of haustra-server")->capture_default_str();
  cmd->add_option("--service", args->service,
                  "service to check (default: the whole server; or haustra.v1.Reconstruction)");
  cmd->add_option("--timeout", args->timeout_s, "seconds to wait for an answer")
      ->capture_default_str();
  client::AddClientSecurityFlags(*cmd, &args->security);
  cmd->callback([args] {
    const int rc = client::RunHealth(*args);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace haustra::cli
