// A running Haustra server: the gRPC server with the Reconstruction service, health checking
// and reflection, the worker pool and the idle-session reaper. No globals: each instance is
// independent (tests run several in one process on 127.0.0.1:0 or in-process channels).
#pragma once

#include <condition_variable>
#include <memory>
#include <mutex>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/config.h"
#include "server/service.h"
#include "server/worker_pool.h"

namespace haustra::server {

// Name under which the service reports its health (besides the server-wide "").
inline constexpr char kServiceName[] = "haustra.v1.Reconstruction";
// The health service name that is SERVING while a new session would be admitted.
inline constexpr char kCapacityServiceName[] = "haustra.v1.Reconstruction/capacity";

class HaustraServer {
 public:
  // Validates the config, builds and starts the server listening on config.listen_address
  // with `credentials`. deps.logger is required.
  static absl::StatusOr<std::unique_ptr<HaustraServer>> Start(
      const ServerConfig& config, std::shared_ptr<grpc::ServerCredentials> credentials,
      ServiceDeps deps);
  // Shuts down (with a zero grace period if Shutdown was not called).
  ~HaustraServer();
  HaustraServer(const HaustraServer&) = delete;
  HaustraServer& operator=(const HaustraServer&) = delete;

  // The port actually bound (useful with port 0).
  int port() const { return port_; }
  std::shared_ptr<grpc::Channel> InProcessChannel();

  // Graceful shutdown: health NOT_SERVING, no new sessions or streams, live streams finish
  // after their accepted frames' updates are delivered; after `grace` the remaining calls are
  // cancelled. Then the workers finish and the sessions are freed. Idempotent.
  void Shutdown(absl::Duration grace);
  // Blocks until Shutdown has completed (from another thread).
  void Wait();

  // Runs the idle reaper once now; returns the sessions it closed (the reaper thread runs it
  // periodically on its own).
  int ReapIdleSessions() { return service_->ReapIdleSessions(); }
  // What the reaper does too, for tests: streams without a first request in time end.
  int TimeOutUnopenedStreams() { return service_->TimeOutUnopenedStreams(); }
  int session_count() const { return service_->session_count(); }

 private:
  HaustraServer() = default;
  void ReaperLoop(absl::Duration period);

  std::unique_ptr<WorkerPool> pool_;
  std::unique_ptr<ReconstructionService> service_;
  std::unique_ptr<grpc::Server> server_;
  std::shared_ptr<spdlog::logger> logger_;
  int port_ = 0;

  std::mutex mu_;
  std::condition_variable cv_;
  bool stop_reaper_ ABSL_GUARDED_BY(mu_) = false;
  bool shut_down_ ABSL_GUARDED_BY(mu_) = false;
  bool shutdown_started_ ABSL_GUARDED_BY(mu_) = false;
  bool admission_ = false;  // admission control on (Limits::admission_target_utilization > 0)
  std::thread reaper_;
};

}  // namespace haustra::server
