// haustra bench --server HOST:PORT --sessions N --fps F --frames M
#include <CLI/CLI.hpp>

#include "client/commands.h"
#include "client/credentials_flags.h"
#include "client/net_commands.h"

namespace haustra::cli {

void AddBenchCommand(CLI::App& app) {
  auto args = std::make_shared<client::BenchArgs>();
  CLI::App* cmd = app.add_subcommand(
      "bench", "N concurrent sessions replaying a phantom sequence: latency and throughput");
  cmd->add_option("--server", args->server, "HOST:PORT of haustra-server")->capture_default_str();
  cmd->add_option("--sessions", args->sessions, "concurrent sessions")->capture_default_str();
  cmd->add_option("--fps", args->fps, "frames per second per session (0: full speed)")
      ->capture_default_str();
  cmd->add_option("--frames", args->frames, "frames per session")->capture_default_str();
  cmd->add_option("--sequence", args->sequence,
                  "sequence folder to replay (default: render a phantom)");
  cmd->add_option("--width", args->width_px, "rendered phantom width, px")->capture_default_str();
  cmd->add_option("--height", args->height_px, "rendered phantom height, px")
      ->capture_default_str();
  cmd->add_option("--pipeline", args->pipeline, "pipeline name (default: the server's)");
  cmd->add_option("--phase", args->phase,
                  "session start times: spread (evenly over one frame interval, as independent "
                  "capsules) or aligned (all at once: bursts of N frames, the worst case)")
      ->capture_default_str()
      ->check(CLI::IsMember({"spread", "aligned"}));
  cmd->add_option("--settle-s", args->settle_s,
                  "after rendering the phantom, wait this long before opening the sessions, s: "
                  "the server's admission counts the CPU other processes used lately, the "
                  "render included")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  client::AddClientSecurityFlags(*cmd, &args->security);
  cmd->callback([args] {
    const int rc = client::RunBench(*args);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace haustra::cli
