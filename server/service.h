// The haustra.v1.Reconstruction service on gRPC's callback API. Reactions never block: frames
// go to their session's queue on the shared worker pool, updates come back through the
// session's outbox, and each stream has at most one read and one write in flight.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <spdlog/logger.h>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/pipeline/reconstructor.h"
#include "haustra/v1/haustra.grpc.pb.h"
#include "server/config.h"
#include "server/load.h"
#include "server/session_registry.h"
#include "server/worker_pool.h"

namespace haustra::server {

// Builds one session's pipeline (production: haustra::MakeReconstructor).
using ReconstructorFactory = std::function<absl::StatusOr<std::unique_ptr<Reconstructor>>(
    std::string_view pipeline, const Camera& camera, const LightCalibration& light,
    const PipelineOptions& options)>;
// Decides who calls (production: Authenticator::Identify). UNAUTHENTICATED on failure.
using IdentifyFunction =
    std::function<absl::StatusOr<std::string>(const grpc::ServerContextBase& context)>;

struct ServiceDeps {
  ReconstructorFactory factory;
  // Pipeline names the factory accepts, and the one used when a session names none.
  std::vector<std::string> pipelines = {"bam"};
  std::string default_pipeline = "bam";
  IdentifyFunction identify;
  bool authentication_enabled = false;
  std::shared_ptr<spdlog::logger> logger;  // required
  std::function<absl::Time()> clock = [] { return absl::Now(); };
  // Called after a stream has detached from its session (its session may be resumed from then
  // on). For tests and metrics; may be empty.
  std::function<void(const std::string& session_id)> on_stream_done;
  // Hands freed heap memory back to the operating system (production: glibc's malloc_trim,
  // which every worker thread's arena needs: the trim threshold covers only the main heap).
  // Called by the reaper on its two ticks after the session count fell; may be empty.
  std::function<void()> release_memory;
  // The cores that other processes on the machine left free since the previous call
  // (production: the online cores less their CPU use, from /proc/stat and /proc/self/stat), for
  // admission control's capacity; called by the reaper on each tick. Empty, or nullopt: every
  // worker counts.
  std::function<std::optional<double>()> free_cpu_cores;
  std::string version = "0.0.0";
};

inline grpc::Status ToGrpcStatus(const absl::Status& status) {
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()),
                      std::string(status.message()));
}

// The status of a session or stream refused because the server drains (UNAVAILABLE).
absl::Status DrainingStatus();

class StreamReactor;  // server/stream_reactor.h

class ReconstructionService final : public v1::Reconstruction::CallbackService {
 public:
  ReconstructionService(const Limits& limits, ServiceDeps deps, WorkerPool* pool);
  ~ReconstructionService() override;

  grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>* Stream(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* CreateSession(grpc::CallbackServerContext* context,
                                          const v1::CreateSessionRequest* request,
                                          v1::SessionInfo* response) override;
  grpc::ServerUnaryReactor* GetSession(grpc::CallbackServerContext* context,
                                       const v1::GetSessionRequest* request,
                                       v1::SessionInfo* response) override;
  grpc::ServerUnaryReactor* ListSessions(grpc::CallbackServerContext* context,
                                         const v1::ListSessionsRequest* request,
                                         v1::ListSessionsResponse* response) override;
  grpc::ServerUnaryReactor* CloseSession(grpc::CallbackServerContext* context,
                                         const v1::CloseSessionRequest* request,
                                         v1::CloseSessionResponse* response) override;
  grpc::ServerWriteReactor<v1::ModelChunk>* GetModel(grpc::CallbackServerContext* context,
                                                     const v1::GetModelRequest* request) override;
  grpc::ServerUnaryReactor* GetServerInfo(grpc::CallbackServerContext* context,
                                          const v1::GetServerInfoRequest* request,
                                          v1::ServerInfo* response) override;

  // Shutdown, step 1: refuse new sessions and streams (UNAVAILABLE); live streams stop reading
  // and finish UNAVAILABLE once their accepted frames' updates are delivered.
  void StartDrain();
  // Waits until every stream has finished, or the deadline; true when none is left.
  bool WaitForStreams(absl::Time deadline);
  // Closes and frees the sessions idle for longer than the idle timeout; returns how many.
  int ReapIdleSessions();
  // Ends the streams that have not sent their first request within first_message_timeout_s
  // (DEADLINE_EXCEEDED); returns how many.
  int TimeOutUnopenedStreams();
  // Closes every session; a stream still attached ends UNAVAILABLE with a message naming how
  // many of its session's accepted frames got no update (the shutdown grace ran out).
  void CloseAllSessions();
  int session_count() const { return registry_.size(); }
  LoadSnapshot Load() const { return load_.Snapshot(absl::Now()); }
  void ReleaseMemory() const {
    if (deps_.release_memory) deps_.release_memory();
  }
  // Admission's capacity from the cores other processes left free (ServiceDeps::free_cpu_cores).
  void UpdateFreeCores() {
    if (!deps_.free_cpu_cores) return;
    if (const std::optional<double> cores = deps_.free_cpu_cores()) load_.SetFreeCores(*cores);
  }

 private:
  friend class StreamReactor;  // the Stream call's reactor: sessions, limits, live streams

  // Opens a new session for `identity` (id from metadata or random).
  absl::StatusOr<std::shared_ptr<Session>> OpenSession(const grpc::ServerContextBase& context,
                                                       const std::string& identity,
                                                       const v1::SessionConfig& config);
  // The session named in the call's metadata, if it belongs to `identity`.
  absl::StatusOr<std::shared_ptr<Session>> FindSession(const grpc::ServerContextBase& context,
                                                       const std::string& identity) const;
  void AddLive(StreamReactor* raw, std::weak_ptr<StreamReactor> reactor);
  void RemoveLive(StreamReactor* raw);

  const Limits limits_;
  const ServiceDeps deps_;
  WorkerPool* const pool_;
  SessionRegistry registry_;
  LoadMeter load_;
  std::atomic<bool> draining_{false};

  std::mutex live_mu_;
  std::condition_variable live_cv_;
  std::map<StreamReactor*, std::weak_ptr<StreamReactor>> live_ ABSL_GUARDED_BY(live_mu_);
};

}  // namespace haustra::server
