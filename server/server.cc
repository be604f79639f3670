#include "server/server.h"

#include <algorithm>
#include <utility>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>

#include "absl/strings/str_cat.h"

namespace haustra::server {

// After the shutdown grace: how long streams get to send their final status.
constexpr absl::Duration kFinishAfterGrace = absl::Seconds(1);

absl::StatusOr<std::unique_ptr<HaustraServer>> HaustraServer::Start(
    const ServerConfig& config, std::shared_ptr<grpc::ServerCredentials> credentials,
    ServiceDeps deps) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  if (!deps.logger || !deps.factory || !deps.identify) {
    return absl::InvalidArgumentError("server dependencies need a logger, a factory and identify");
  }
  std::unique_ptr<HaustraServer> server(new HaustraServer());
  server->logger_ = deps.logger;
  server->pool_ = std::make_unique<WorkerPool>(config.ResolvedWorkerThreads());
  server->service_ =
      std::make_unique<ReconstructionService>(config.limits, std::move(deps), server->pool_.get());

  // Both are process-wide switches of gRPC that every server built afterwards reads.
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(config.listen_address, std::move(credentials), &server->port_);
  builder.RegisterService(server->service_.get());
  builder.SetMaxReceiveMessageSize(static_cast<int>(config.limits.max_message_bytes));
  builder.SetMaxSendMessageSize(static_cast<int>(config.limits.max_message_bytes));
  // Keepalive: a peer that vanished without closing its connection is noticed within
  // keepalive_time_s + keepalive_timeout_s, and its streams end (their sessions go idle, ready
  // for a resume). Clients may ping every kMinClientPingIntervalS, with or without a call.
  const int keepalive_ms = static_cast<int>(config.limits.keepalive_time_s * 1000.0);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, keepalive_ms);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS,
                             static_cast<int>(config.limits.keepalive_timeout_s * 1000.0));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS,
                             static_cast<int>(kMinClientPingIntervalS * 1000.0));
  server->server_ = builder.BuildAndStart();
  if (!server->server_ || server->port_ == 0) {
    return absl::UnavailableError(
        absl::StrCat("cannot listen on ", config.listen_address,
                     " (address in use, or not an address of this machine?)"));
  }
  grpc::HealthCheckServiceInterface* health = server->server_->GetHealthCheckService();
  if (health != nullptr) {
    health->SetServingStatus("", true);
    health->SetServingStatus(kServiceName, true);
    health->SetServingStatus(kCapacityServiceName, true);
  }
  const absl::Duration period = std::clamp(
      absl::Seconds(std::min(config.limits.idle_timeout_s, config.limits.first_message_timeout_s)) /
          4,
      absl::Milliseconds(100), absl::Seconds(10));
  server->admission_ = config.limits.admission_target_utilization > 0.0;
  server->service_->UpdateFreeCores();  // the first sample: the reaper's first tick has a rate
  server->reaper_ = std::thread([raw = server.get(), period] { raw->ReaperLoop(period); });
  server->logger_->info("event=server_started listen={} port={} workers={}",
                        config.listen_address, server->port_, server->pool_->size());
  return server;
}

HaustraServer::~HaustraServer() { Shutdown(absl::ZeroDuration()); }

std::shared_ptr<grpc::Channel> HaustraServer::InProcessChannel() {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(-1);
  return server_->InProcessChannel(args);
}

void HaustraServer::ReaperLoop(absl::Duration period) {
  std::unique_lock<std::mutex> lock(mu_);
  int sessions_before = service_->session_count();
  int trims_due = 0;
  while (!stop_reaper_) {
    cv_.wait_for(lock, absl::ToChronoMilliseconds(period), [this] { return stop_reaper_; });
    if (stop_reaper_) break;
    lock.unlock();
    service_->ReapIdleSessions();
    service_->TimeOutUnopenedStreams();
    service_->UpdateFreeCores();
    // A closed session's memory is freed when its last stream or queued task lets go of it,
    // which may be after the tick that saw it go: trim on this tick and the next.
    const int sessions = service_->session_count();
    if (sessions < sessions_before) trims_due = 2;
    sessions_before = sessions;
    if (trims_due > 0) {
      --trims_due;
      service_->ReleaseMemory();
    }
    if (grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService()) {
      const LoadSnapshot load = service_->Load();
      health->SetServingStatus(kCapacityServiceName, !admission_ || load.spare_sessions > 0);
    }
    lock.lock();
  }
}

void HaustraServer::Shutdown(absl::Duration grace) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (shutdown_started_) return;
    shutdown_started_ = true;
    stop_reaper_ = true;
  }
  cv_.notify_all();
  if (reaper_.joinable()) reaper_.join();
  logger_->info("event=shutdown_started grace_s={}", absl::ToDoubleSeconds(grace));
  if (grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService()) {
    health->SetServingStatus("", false);
    health->SetServingStatus(kServiceName, false);
    health->SetServingStatus(kCapacityServiceName, false);
  }
  const absl::Time deadline = absl::Now() + grace;
  service_->StartDrain();
  // Streams finish once their accepted frames' updates are out. Those still waiting at the
  // deadline are told so (UNAVAILABLE, naming the frames without an update) and given a moment
  // to send that status before gRPC cancels what is left.
  if (!service_->WaitForStreams(deadline)) {
    service_->CloseAllSessions();
    service_->WaitForStreams(absl::Now() + kFinishAfterGrace);
  }
  server_->Shutdown(absl::ToChronoTime(deadline));  // other calls: until the deadline
  server_->Wait();
  service_->CloseAllSessions();
  pool_.reset();  // runs what is queued (closed sessions skip their frames), joins the workers
  logger_->info("event=shutdown_done");
  {
    std::lock_guard<std::mutex> lock(mu_);
    shut_down_ = true;
  }
  cv_.notify_all();
}

void HaustraServer::Wait() {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [this] { return shut_down_; });
}

}  // namespace haustra::server
