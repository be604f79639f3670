// haustra-server: the reconstruction service. Configuration from flags and HAUSTRA_*
// environment variables (flags win), validated once; SIGTERM / SIGINT drain and stop.
#include <csignal>
#include <malloc.h>
#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <string_view>

#include <CLI/CLI.hpp>
#include <opencv2/core/utility.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "core/common/heap.h"
#include "core/pipeline/pipelines.h"
#include "server/config.h"
#include "server/cpu_share.h"
#include "server/security.h"
#include "server/server.h"
#include "server/warm_up.h"

namespace {

using haustra::server::Authenticator;
using haustra::server::HaustraServer;
using haustra::server::OtherCpuMeter;
using haustra::server::ServerConfig;
using haustra::server::TokenReloader;

// Exit codes besides 0 (a clean shutdown after SIGTERM / SIGINT).
constexpr int kExitStartFailed = 1;  // the server or the token reloader could not start
constexpr int kExitBadConfig = 2;    // a flag, variable or file of the configuration is wrong

// Where the server listens and with what protection.
void AddTransportFlags(CLI::App& app, ServerConfig& config) {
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
}

// What one client may ask of the server (server/config.h, Limits).
void AddLimitFlags(CLI::App& app, haustra::server::Limits& limits) {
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
  app.add_option("--admission-utilization", limits.admission_target_utilization,
                 "share of the workers' time admitted sessions may fill (0: no admission control)")
      ->envname("HAUSTRA_ADMISSION_UTILIZATION")
      ->capture_default_str();
  app.add_option("--admission-fps", limits.admission_assumed_fps,
                 "a new session's frame rate before its own is measured")
      ->envname("HAUSTRA_ADMISSION_FPS")
      ->capture_default_str();
  app.add_option("--model-max-trajectory-points", limits.max_model_trajectory_points,
                 "most trajectory points GetModel sends (beyond: every k-th pose and the last)")
      ->envname("HAUSTRA_MODEL_MAX_TRAJECTORY_POINTS")
      ->capture_default_str();
  app.add_option("--resume-window", limits.resume_window,
                 "updates a session keeps after writing them, re-sent on resume")
      ->envname("HAUSTRA_RESUME_WINDOW")
      ->capture_default_str();
  app.add_option("--first-message-timeout", limits.first_message_timeout_s,
                 "seconds a stream may wait before its first request (open / resume)")
      ->envname("HAUSTRA_FIRST_MESSAGE_TIMEOUT_S")
      ->capture_default_str();
  app.add_option("--keepalive-time", limits.keepalive_time_s,
                 "seconds without traffic before the server pings a connection")
      ->envname("HAUSTRA_KEEPALIVE_TIME_S")
      ->capture_default_str();
  app.add_option("--keepalive-timeout", limits.keepalive_timeout_s,
                 "seconds a ping may go unanswered before the connection is closed")
      ->envname("HAUSTRA_KEEPALIVE_TIMEOUT_S")
      ->capture_default_str();
}

// Threads, memory, shutdown and logging of the process.
void AddProcessFlags(CLI::App& app, ServerConfig& config) {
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
  app.add_option("--malloc-arenas", config.malloc_arenas,
                 "heap arenas the threads share (0: one per worker thread)")
      ->envname("HAUSTRA_MALLOC_ARENAS")
      ->capture_default_str();
  app.add_option("--admission-other-processes", config.admission_counts_other_processes,
                 "admission counts only the cores other processes leave free (true / false)")
      ->envname("HAUSTRA_ADMISSION_OTHER_PROCESSES")
      ->capture_default_str();
  app.add_option("--warm-up-frames", config.warm_up_frames,
                 "phantom frames each worker's pipeline runs before the server listens (0: none)")
      ->envname("HAUSTRA_WARM_UP_FRAMES")
      ->capture_default_str();
  app.add_option("--shutdown-grace", config.shutdown_grace_s,
                 "seconds to finish frames in flight on SIGTERM")
      ->envname("HAUSTRA_SHUTDOWN_GRACE_S")
      ->capture_default_str();
  app.add_option("--log-level", config.log_level, "trace debug info warn error critical off")
      ->envname("HAUSTRA_LOG_LEVEL")
      ->capture_default_str();
}

// Logs `status` as event=`event` and returns `exit_code`, for main to return.
int LogFailure(spdlog::logger& logger, std::string_view event, const absl::Status& status,
               int exit_code) {
  logger.error("event={} error=\"{}\"", event, std::string(status.message()));
  return exit_code;
}

// Structured lines on stderr, UTC timestamps with milliseconds.
std::shared_ptr<spdlog::logger> MakeLogger() {
  auto logger = std::make_shared<spdlog::logger>(
      "haustra-server", std::make_shared<spdlog::sinks::stderr_color_sink_mt>());
  logger->set_pattern("%Y-%m-%dT%H:%M:%S.%eZ level=%l %v", spdlog::pattern_time_type::utc);
  return logger;
}

// The process-wide settings of a validated config: OpenCV's thread count and glibc's arena
// count, trim and mmap thresholds. Here rather than in HaustraServer (several may live in one
// test process); before any thread but this one runs, so that no arena is made beyond the count.
void ApplyProcessSettings(const ServerConfig& config) {
  mallopt(M_ARENA_MAX, config.malloc_arenas > 0 ? config.malloc_arenas : config.ResolvedWorkerThreads());
  if (config.opencv_threads > 0) cv::setNumThreads(config.opencv_threads);
  haustra::RetainFreedHeap(config.malloc_retain_mib);
}

// The process's resident set, MiB (/proc/self/statm), for the log; 0 when unreadable.
double ResidentMib() {
  std::ifstream statm("/proc/self/statm");
  long long pages_total = 0, pages_resident = 0;
  if (!(statm >> pages_total >> pages_resident)) return 0.0;
  return static_cast<double>(pages_resident) * static_cast<double>(sysconf(_SC_PAGESIZE)) /
         (1024.0 * 1024.0);
}

// Blocks SIGTERM and SIGINT in the calling thread, for WaitForStopSignal to take them. Call
// before any thread exists: every later thread inherits the blocked mask.
sigset_t BlockStopSignals() {
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  return stop_signals;
}

// With a tokens file: a thread that re-reads it on SIGHUP and logs the outcome. Without one
// there is nothing to re-read: SIGHUP is ignored (it must not kill the server) and the result
// is null.
absl::StatusOr<std::unique_ptr<TokenReloader>> StartTokenReloader(
    const haustra::server::SecurityConfig& security, Authenticator* authenticator,
    std::shared_ptr<spdlog::logger> logger) {
  if (security.tokens_file.empty()) {
    std::signal(SIGHUP, SIG_IGN);
    return nullptr;
  }
  return TokenReloader::Start(
      authenticator, [logger](const absl::Status& status, size_t token_count) {
        if (status.ok()) {
          logger->info("event=tokens_reloaded tokens={}", token_count);
        } else {
          logger->warn("event=tokens_reload_failed tokens={} error=\"{}\"", token_count,
                       std::string(status.message()));
        }
      });
}

// The service's dependencies in production: the real pipelines, `authenticator` (which must
// outlive the server) deciding who calls.
haustra::server::ServiceDeps MakeServiceDeps(const ServerConfig& config,
                                             Authenticator* authenticator,
                                             std::shared_ptr<spdlog::logger> logger) {
  haustra::server::ServiceDeps deps;
  deps.factory = [](std::string_view pipeline, const haustra::Camera& camera,
                    const haustra::LightCalibration& light,
                    const haustra::PipelineOptions& options) {
    return haustra::MakeReconstructor(pipeline, camera, light, options);
  };
  deps.pipelines = haustra::PipelineNames();
  deps.default_pipeline = "bam";
  deps.identify = [authenticator](const grpc::ServerContextBase& context) {
    return authenticator->Identify(context);
  };
  deps.authentication_enabled = authenticator->authentication_enabled();
  deps.logger = std::move(logger);
  deps.version = HAUSTRA_VERSION;
  if (config.admission_counts_other_processes) {
    deps.free_cpu_cores = [meter = std::make_shared<OtherCpuMeter>()] { return meter->FreeCores(); };
  }
  deps.release_memory = [logger = deps.logger] {
    const double before_mib = ResidentMib();
    malloc_trim(0);
    const struct mallinfo2 heap = mallinfo2();
    logger->info(
        "event=memory_released rss_before_mib={:.1f} rss_after_mib={:.1f} heap_in_use_mib={:.1f}",
        before_mib, ResidentMib(), static_cast<double>(heap.uordblks + heap.hblkhd) / (1 << 20));
  };
  return deps;
}

std::string BoundAddress(const std::string& listen, int port) {
  const size_t colon = listen.rfind(':');
  return listen.substr(0, colon) + ":" + std::to_string(port);
}

// Waits for SIGTERM or SIGINT (blocked by BlockStopSignals) and logs which one came.
void WaitForStopSignal(const sigset_t& stop_signals, spdlog::logger& logger) {
  int signal_number = 0;
  sigwait(&stop_signals, &signal_number);
  logger.info("event=signal signal={}", signal_number == SIGTERM ? "SIGTERM" : "SIGINT");
}

}  // namespace

int main(int argc, char** argv) {
  // 1. Configuration: flags, then HAUSTRA_* variables for the flags not given.
  ServerConfig config;
  CLI::App app{"haustra-server: streaming reconstruction of haustral folds from capsule video"};
  AddTransportFlags(app, config);
  AddLimitFlags(app, config.limits);
  AddProcessFlags(app, config);
  CLI11_PARSE(app, argc, argv);

  std::shared_ptr<spdlog::logger> logger = MakeLogger();
  if (absl::Status s = config.Validate(); !s.ok()) {
    return LogFailure(*logger, "bad_config", s, kExitBadConfig);
  }
  logger->set_level(spdlog::level::from_str(config.log_level));
  ApplyProcessSettings(config);
  logger->flush_on(spdlog::level::info);
  const sigset_t stop_signals = BlockStopSignals();

  // 2. Who may call, and over what transport.
  absl::StatusOr<std::unique_ptr<Authenticator>> authenticator =
      Authenticator::Create(config.security);
  if (!authenticator.ok()) {
    return LogFailure(*logger, "bad_config", authenticator.status(), kExitBadConfig);
  }
  absl::StatusOr<std::unique_ptr<TokenReloader>> reloader =
      StartTokenReloader(config.security, authenticator->get(), logger);
  if (!reloader.ok()) return LogFailure(*logger, "start_failed", reloader.status(), kExitStartFailed);
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
      haustra::server::MakeServerCredentials(config.security, config.listen_address);
  if (!credentials.ok()) {
    return LogFailure(*logger, "bad_config", credentials.status(), kExitBadConfig);
  }
  logger->info("event=transport {}",
               haustra::server::DescribeTransport(config.security, config.listen_address));

  // 3. The pipelines warmed up on every worker, then the server.
  haustra::server::ServiceDeps deps = MakeServiceDeps(config, authenticator->get(), logger);
  if (config.warm_up_frames > 0) {
    absl::StatusOr<haustra::server::WarmUpReport> warm = haustra::server::WarmUp(
        deps.factory, deps.default_pipeline, config.ResolvedWorkerThreads(), config.warm_up_frames);
    if (!warm.ok()) return LogFailure(*logger, "start_failed", warm.status(), kExitStartFailed);
    malloc_trim(0);
    logger->info("event=warm_up frames={} posed={} seconds={:.2f} rss_mib={:.1f}", warm->frames,
                 warm->posed, warm->seconds, ResidentMib());
  }
  absl::StatusOr<std::unique_ptr<HaustraServer>> server =
      HaustraServer::Start(config, *std::move(credentials), std::move(deps));
  if (!server.ok()) return LogFailure(*logger, "start_failed", server.status(), kExitStartFailed);
  // Scripts read the bound address (with --listen HOST:0) from this line.
  std::cout << "haustra-server listening on " << BoundAddress(config.listen_address, (*server)->port())
            << std::endl;

  // 4. Until SIGTERM / SIGINT, then drain: the frames in flight get shutdown_grace_s to finish.
  WaitForStopSignal(stop_signals, *logger);
  (*server)->Shutdown(absl::Seconds(config.shutdown_grace_s));
  return 0;
}
