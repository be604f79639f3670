// haustra-server: the reconstruction service. Configuration from flags and HAUSTRA_*
// environment variables (flags win), validated once; SIGTERM / SIGINT drain and stop.
#include <csignal>
#include <malloc.h>
#include <pthread.h>
#include <signal.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>
#include <opencv2/core/utility.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "core/pipeline/pipelines.h"
#include "server/config.h"
#include "server/security.h"
#include "server/server.h"

namespace {

std::string BoundAddress(const std::string& listen, int port) {
  const size_t colon = listen.rfind(':');
  return listen.substr(0, colon) + ":" + std::to_string(port);
}

}  // namespace

int main(int argc, char** argv) {
  using haustra::server::ServerConfig;
  ServerConfig config;
  haustra::server::Limits& limits = config.limits;
  CLI::App app{"haustra-server: streaming reconstruction of haustral folds from capsule video"};
  app.add_option("--listen", config.listen_address, "HOST:PORT to listen on (port 0: any free)")
      ->envname("HAUSTRA_LISTEN")
      ->capture_default_str();
  app.add_option("--tls-cert", config.security.tls_cert_file, "PEM server certificate chain")
      ->envname("HAUSTRA_SERVER_TLS_CERT");
  app.add_option("--tls-key", config.security.tls_key_file, "PEM private key")
      ->envname("HAUSTRA_SERVER_TLS_KEY");
  app.add_option("--tls-client-ca", config.security.tls_client_ca_file,
                 "PEM CA for client certificates (mutual TLS)")
      ->envname("HAUSTRA_TLS_CLIENT_CA");
  app.add_option("--tokens-file", config.security.tokens_file,
                 "bearer tokens, one \"token identity\" per line (SIGHUP re-reads it)")
      ->envname("HAUSTRA_TOKENS_FILE");
  app.add_flag("--allow-insecure-remote", config.security.allow_insecure_remote,
               "allow plain text on a non-loopback address")
      ->envname("HAUSTRA_ALLOW_INSECURE_REMOTE");
  app.add_option("--max-message-bytes", limits.max_message_bytes, "largest request message")
      ->envname("HAUSTRA_MAX_MESSAGE_BYTES")
      ->capture_default_str();
  app.add_option("--max-image-width", limits.max_image_width_px, "largest image width, px")
      ->envname("HAUSTRA_MAX_IMAGE_WIDTH")
      ->capture_default_str();
  app.add_option("--max-image-height", limits.max_image_height_px, "largest image height, px")
      ->envname("HAUSTRA_MAX_IMAGE_HEIGHT")
      ->capture_default_str();
  app.add_option("--max-sessions", limits.max_sessions, "sessions held at once")
      ->envname("HAUSTRA_MAX_SESSIONS")
      ->capture_default_str();
  app.add_option("--max-frames-in-flight", limits.max_frames_in_flight,
                 "frames per session between acceptance and delivery")
      ->envname("HAUSTRA_MAX_FRAMES_IN_FLIGHT")
      ->capture_default_str();
  app.add_option("--idle-timeout", limits.idle_timeout_s, "seconds a session without stream is kept")
      ->envname("HAUSTRA_IDLE_TIMEOUT_S")
      ->capture_default_str();
  app.add_option("--model-chunk-bytes", limits.model_chunk_bytes, "largest GetModel chunk")
      ->envname("HAUSTRA_MODEL_CHUNK_BYTES")
      ->capture_default_str();
  app.add_option("--resume-window", limits.resume_window,
                 "updates a session keeps after writing them, re-sent on resume")
      ->envname("HAUSTRA_RESUME_WINDOW")
      ->capture_default_str();
  app.add_option("--workers", config.worker_threads, "pipeline worker threads (0: one per core)")
      ->envname("HAUSTRA_WORKERS")
      ->capture_default_str();
  app.add_option("--opencv-threads", config.opencv_threads,
                 "OpenCV threads inside one pipeline call (1: none besides the worker; 0: "
                 "OpenCV's default, one per core)")
      ->envname("HAUSTRA_OPENCV_THREADS")
      ->capture_default_str();
  app.add_option("--malloc-retain-mib", config.malloc_retain_mib,
                 "MiB of freed heap the allocator keeps for reuse rather than returning to the "
                 "kernel (0: glibc's default)")
      ->envname("HAUSTRA_MALLOC_RETAIN_MIB")
      ->capture_default_str();
  app.add_option("--shutdown-grace", config.shutdown_grace_s,
                 "seconds to finish frames in flight on SIGTERM")
      ->envname("HAUSTRA_SHUTDOWN_GRACE_S")
      ->capture_default_str();
  app.add_option("--log-level", config.log_level, "trace debug info warn error critical off")
      ->envname("HAUSTRA_LOG_LEVEL")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  auto logger = std::make_shared<spdlog::logger>(
      "haustra-server", std::make_shared<spdlog::sinks::stderr_color_sink_mt>());
  logger->set_pattern("%Y-%m-%dT%H:%M:%S.%eZ level=%l %v", spdlog::pattern_time_type::utc);
  if (absl::Status s = config.Validate(); !s.ok()) {
    logger->error("event=bad_config error=\"{}\"", std::string(s.message()));
    return 2;
  }
  logger->set_level(spdlog::level::from_str(config.log_level));
  // Process-wide, so here rather than in HaustraServer (several may live in one test process).
  if (config.opencv_threads > 0) cv::setNumThreads(config.opencv_threads);
  if (config.malloc_retain_mib > 0) {
    const int bytes = config.malloc_retain_mib * 1024 * 1024;
    mallopt(M_MMAP_THRESHOLD, std::min(bytes, 32 * 1024 * 1024));  // glibc's upper bound
    mallopt(M_TRIM_THRESHOLD, bytes);
  }
  logger->flush_on(spdlog::level::info);

  // Before any thread exists: SIGTERM / SIGINT are taken by sigwait below, SIGHUP by the
  // token reloader; every later thread inherits the blocked mask.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

  absl::StatusOr<std::unique_ptr<haustra::server::Authenticator>> authenticator =
      haustra::server::Authenticator::Create(config.security);
  if (!authenticator.ok()) {
    logger->error("event=bad_config error=\"{}\"", std::string(authenticator.status().message()));
    return 2;
  }
  std::unique_ptr<haustra::server::TokenReloader> reloader;
  // Without a tokens file there is nothing to re-read: SIGHUP must not kill the server.
  if (config.security.tokens_file.empty()) std::signal(SIGHUP, SIG_IGN);
  if (!config.security.tokens_file.empty()) {
    absl::StatusOr<std::unique_ptr<haustra::server::TokenReloader>> started =
        haustra::server::TokenReloader::Start(
            authenticator->get(), [logger](const absl::Status& status, size_t token_count) {
              if (status.ok()) {
                logger->info("event=tokens_reloaded tokens={}", token_count);
              } else {
                logger->warn("event=tokens_reload_failed tokens={} error=\"{}\"", token_count,
                             std::string(status.message()));
              }
            });
    if (!started.ok()) {
      logger->error("event=start_failed error=\"{}\"", std::string(started.status().message()));
      return 1;
    }
    reloader = *std::move(started);
  }
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
      haustra::server::MakeServerCredentials(config.security, config.listen_address);
  if (!credentials.ok()) {
    logger->error("event=bad_config error=\"{}\"", std::string(credentials.status().message()));
    return 2;
  }
  logger->info("event=transport {}",
               haustra::server::DescribeTransport(config.security, config.listen_address));

  haustra::server::ServiceDeps deps;
  deps.factory = [](std::string_view pipeline, const haustra::Camera& camera,
                    const haustra::LightCalibration& light,
                    const haustra::PipelineOptions& options) {
    return haustra::MakeReconstructor(pipeline, camera, light, options);
  };
  deps.pipelines = haustra::PipelineNames();
  deps.default_pipeline = "bam";
  haustra::server::Authenticator* auth = authenticator->get();
  deps.identify = [auth](const grpc::ServerContextBase& context) { return auth->Identify(context); };
  deps.authentication_enabled = auth->authentication_enabled();
  deps.logger = logger;
  deps.version = HAUSTRA_VERSION;

  absl::StatusOr<std::unique_ptr<haustra::server::HaustraServer>> server =
      haustra::server::HaustraServer::Start(config, *std::move(credentials), std::move(deps));
  if (!server.ok()) {
    logger->error("event=start_failed error=\"{}\"", std::string(server.status().message()));
    return 1;
  }
  // Scripts read the bound address (with --listen HOST:0) from this line.
  std::cout << "haustra-server listening on " << BoundAddress(config.listen_address, (*server)->port())
            << std::endl;

  int signal_number = 0;
  sigwait(&stop_signals, &signal_number);
  logger->info("event=signal signal={}", signal_number == SIGTERM ? "SIGTERM" : "SIGINT");
  (*server)->Shutdown(absl::Seconds(config.shutdown_grace_s));
  return 0;
}
