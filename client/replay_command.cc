// haustra replay SOURCE --server HOST:PORT [--out DIR] [--fps F] [--camera FILE]
#include <CLI/CLI.hpp>

#include "client/commands.h"
#include "client/credentials_flags.h"
#include "client/net_commands.h"

namespace haustra::cli {

void AddReplayCommand(CLI::App& app) {
  auto args = std::make_shared<client::ReplayArgs>();
  CLI::App* cmd = app.add_subcommand(
      "replay", "stream a sequence folder, a video or an image glob through a server");
  cmd->add_option("SOURCE", args->source,
                  "sequence folder, video file (cv::VideoCapture) or quoted image glob")
      ->required();
  cmd->add_option("--server", args->server, "HOST:PORT of haustra-server")->capture_default_str();
  cmd->add_option("--out", args->out,
                  "write trajectory.tum, folds.json, frames.jsonl, contours.ply, folds.ply "
                  "and report.json (scored against gt/ when present) here");
  cmd->add_option("--fps", args->fps, "send frames at this rate, as a capsule would (default: as "
                                      "fast as the server takes them)");
  cmd->add_option("--camera", args->camera, "camera.yaml (required for videos and globs)");
  cmd->add_option("--pipeline", args->pipeline, "pipeline name (default: the server's)");
  cmd->add_option("--depth-model", args->depth_model, "near_light or paper");
  cmd->add_option("--label", args->label, "session label (kept in memory only, never logged)");
  cmd->add_option("--reconnects", args->reconnects,
                  "after a dropped connection, resume the session and go on, at most this many "
                  "times (0: fail at once)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag("--no-reopen", args->no_reopen,
                "when a resume finds the session gone (server restarted), stop instead of "
                "opening a new session for the remaining frames");
  cmd->add_flag("--quiet", args->quiet, "no progress bar");
  client::AddClientSecurityFlags(*cmd, &args->security);
  cmd->callback([args] {
    const int rc = client::RunReplay(*args);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace haustra::cli
