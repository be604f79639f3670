#include "server/service.h"

#include <algorithm>
#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "proto/convert/convert.h"
#include "server/image_header.h"
#include "server/image_integrity.h"
#include "server/stream_reactor.h"

namespace haustra::server {
namespace {

constexpr size_t kMaxLabelBytes = 256;

std::optional<std::string> MetadataSessionId(const grpc::ServerContextBase& context) {
  const auto& metadata = context.client_metadata();
  auto it = metadata.find(kSessionIdMetadataKey);
  if (it == metadata.end()) return std::nullopt;
  return std::string(it->second.data(), it->second.size());
}

absl::StatusOr<std::string> RequiredSessionId(const grpc::ServerContextBase& context) {
  std::optional<std::string> id = MetadataSessionId(context);
  if (!id) {
    return absl::InvalidArgumentError(
        "this call needs the session id in request metadata \"haustra-session-id\"");
  }
  if (absl::Status s = ValidateSessionId(*id); !s.ok()) return s;
  return *id;
}

// A unary call answered at once: fn's status, converted to gRPC's, finishes the call.
template <typename Fn>
grpc::ServerUnaryReactor* FinishUnary(grpc::CallbackServerContext* context, Fn&& fn) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(fn()));
  return reactor;
}

}  // namespace

absl::Status DrainingStatus() {
  return absl::UnavailableError(
      "the server is shutting down and takes no new sessions or streams; reconnect");
}

// ---------------------------------------------------------------------------------------------
// GetModel: the model is taken on the session's queue (after the frames accepted so far), then
// written chunk by chunk, one write in flight.

class ModelReactor final : public grpc::ServerWriteReactor<v1::ModelChunk>,
                           public std::enable_shared_from_this<ModelReactor> {
 public:
  void Start(absl::StatusOr<std::shared_ptr<Session>> session, int64_t chunk_bytes,
             int64_t max_trajectory_points) {
    self_ = shared_from_this();
    if (!session.ok()) {
      {
        std::lock_guard<std::mutex> lock(mu_);
        finished_ = true;
      }
      Finish(ToGrpcStatus(session.status()));
      return;
    }
    std::weak_ptr<ModelReactor> weak = self_;
    const std::string id = (*session)->id();
    (*session)->PostModel(max_trajectory_points, [weak, id, chunk_bytes, max_trajectory_points](
                              const ReconstructionModel& model, int64_t next_index) {
      std::shared_ptr<ModelReactor> reactor = weak.lock();
      if (!reactor) return;
      reactor->Deliver(
          convert::ToChunks(model, id, next_index, chunk_bytes, max_trajectory_points));
    });
  }

  void Deliver(convert::ModelChunks chunks) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      chunks_ = std::move(chunks);
      ready_ = true;
    }
    Pump();
  }

  void OnWriteDone(bool ok) override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      write_in_flight_ = false;
      ++next_;
      if (!ok) cancelled_ = true;
    }
    Pump();
  }
  void OnCancel() override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      cancelled_ = true;
    }
    Pump();
  }
  void OnDone() override { std::shared_ptr<ModelReactor> self = std::move(self_); }

 private:
  void Pump() {
    const v1::ModelChunk* write = nullptr;
    std::optional<grpc::Status> finish;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (finished_ || write_in_flight_) return;
      if (cancelled_) {
        finish = grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
      } else if (ready_ && next_ < chunks_.chunks.size()) {
        write = chunks_.chunks[next_];
        write_in_flight_ = true;
      } else if (ready_) {
        finish = grpc::Status::OK;
      }
      if (finish) finished_ = true;
    }
    if (write) StartWrite(write);
    if (finish) Finish(*finish);
  }

  std::shared_ptr<ModelReactor> self_;
  std::mutex mu_;
  convert::ModelChunks chunks_ ABSL_GUARDED_BY(mu_);
  size_t next_ ABSL_GUARDED_BY(mu_) = 0;
  bool ready_ ABSL_GUARDED_BY(mu_) = false;
  bool write_in_flight_ ABSL_GUARDED_BY(mu_) = false;
  bool cancelled_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
};

// ---------------------------------------------------------------------------------------------

ReconstructionService::ReconstructionService(const Limits& limits, ServiceDeps deps,
                                             WorkerPool* pool)
    : limits_(limits),
      deps_(std::move(deps)),
      pool_(pool),
      registry_(limits.max_sessions),
      load_(LoadOptions{.workers = static_cast<int>(pool->size()),
                        .target_utilization = limits.admission_target_utilization,
                        .assumed_fps = limits.admission_assumed_fps}) {}

ReconstructionService::~ReconstructionService() { CloseAllSessions(); }

void ReconstructionService::AddLive(StreamReactor* raw, std::weak_ptr<StreamReactor> reactor) {
  std::lock_guard<std::mutex> lock(live_mu_);
  live_.emplace(raw, std::move(reactor));
}

void ReconstructionService::RemoveLive(StreamReactor* raw) {
  {
    std::lock_guard<std::mutex> lock(live_mu_);
    live_.erase(raw);
  }
  live_cv_.notify_all();
}

bool ReconstructionService::WaitForStreams(absl::Time deadline) {
  std::unique_lock<std::mutex> lock(live_mu_);
  return live_cv_.wait_until(lock, absl::ToChronoTime(deadline), [this] { return live_.empty(); });
}

absl::StatusOr<std::shared_ptr<Session>> ReconstructionService::OpenSession(
    const grpc::ServerContextBase& context, const std::string& identity,
    const v1::SessionConfig& config) {
  if (draining_) return DrainingStatus();
  if (absl::Status s = registry_.CheckCapacity(); !s.ok()) return s;
  std::string id;
  if (std::optional<std::string> chosen = MetadataSessionId(context)) {
    if (absl::Status s = ValidateSessionId(*chosen); !s.ok()) return s;
    id = *std::move(chosen);
  } else {
    id = RandomSessionId();
  }
  if (!config.has_camera()) {
    return absl::InvalidArgumentError("config.camera is required (the capsule's camera model)");
  }
  if (config.camera().width_px() > limits_.max_image_width_px ||
      config.camera().height_px() > limits_.max_image_height_px) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "config.camera is ", config.camera().width_px(), " x ", config.camera().height_px(),
        " px, over this server's image limit of ", limits_.max_image_width_px, " x ",
        limits_.max_image_height_px, " px"));
  }
  if (const std::string& mask = config.camera().mask_png(); !mask.empty()) {
    // Checked whole before decoding, as frames are: a corrupt PNG is refused with a reason.
    absl::StatusOr<ImageHeader> header = ReadImageHeader(mask);
    absl::Status whole = header.ok() ? CheckImageIntegrity(mask, header->format) : header.status();
    if (whole.ok() && header->format != ImageHeader::Format::kPng) {
      whole = absl::InvalidArgumentError("a JPEG, not a PNG");
    }
    if (!whole.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("config.camera.mask_png: ", whole.message()));
    }
  }
  absl::StatusOr<Camera> camera = convert::FromProto(config.camera());
  if (!camera.ok()) return camera.status();
  LightCalibration light;  // known = false
  if (config.has_light()) {
    absl::StatusOr<LightCalibration> known = convert::FromProto(config.light());
    if (!known.ok()) return known.status();
    light = *known;
  }
  absl::StatusOr<PipelineOptions> options = convert::FromProto(config.options());
  if (!options.ok()) return options.status();
  if (options->dense_depth) {
    return absl::UnimplementedError(
        "config.options.dense_depth: this server does not compute dense depth maps yet; open "
        "the session without it");
  }
  const std::string pipeline = config.pipeline().empty() ? deps_.default_pipeline : config.pipeline();
  if (std::find(deps_.pipelines.begin(), deps_.pipelines.end(), pipeline) ==
      deps_.pipelines.end()) {
    return absl::InvalidArgumentError(absl::StrCat("config.pipeline \"", pipeline,
                                                   "\" is unknown; this server has: ",
                                                   absl::StrJoin(deps_.pipelines, ", ")));
  }
  if (config.label().size() > kMaxLabelBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("config.label has ", config.label().size(), " bytes; at most ",
                     kMaxLabelBytes));
  }
  // Admitted before the pipeline is built: a refusal costs the server little.
  const int64_t pixels = static_cast<int64_t>(camera->width_px()) * camera->height_px();
  std::shared_ptr<SessionLoad> load;
  if (limits_.admission_target_utilization > 0.0) {
    absl::StatusOr<std::shared_ptr<SessionLoad>> admitted = load_.AdmitSession(pixels, absl::Now());
    if (!admitted.ok()) {
      deps_.logger->info("event=session_refused identity={} reason=capacity sessions={}", identity,
                         registry_.size());
      return admitted.status();
    }
    load = *std::move(admitted);
  } else {
    load = load_.AddSession(pixels);
  }
  absl::StatusOr<std::unique_ptr<Reconstructor>> reconstructor =
      deps_.factory(pipeline, *camera, light, *options);
  if (!reconstructor.ok()) {
    return absl::Status(reconstructor.status().code(),
                        absl::StrCat("pipeline \"", pipeline,
                                     "\": ", reconstructor.status().message()));
  }
  v1::SessionConfig stored = config;
  stored.set_pipeline(pipeline);
  auto session = std::make_shared<Session>(id, identity, std::move(stored),
                                           *std::move(reconstructor), pool_, deps_.clock(),
                                           limits_.resume_window, &load_, std::move(load));
  if (absl::Status s = registry_.Add(session); !s.ok()) return s;
  // The label may identify a patient: never logged.
  deps_.logger->info(
      "event=session_created session={} identity={} pipeline={} camera={}x{} metric_scale={} "
      "sessions={}",
      id, identity, pipeline, camera->width_px(), camera->height_px(), light.known,
      registry_.size());
  return session;
}

absl::StatusOr<std::shared_ptr<Session>> ReconstructionService::FindSession(
    const grpc::ServerContextBase& context, const std::string& identity) const {
  absl::StatusOr<std::string> id = RequiredSessionId(context);
  if (!id.ok()) return id.status();
  return registry_.Find(*id, identity);
}

grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>* ReconstructionService::Stream(
    grpc::CallbackServerContext* context) {
  auto reactor = std::make_shared<StreamReactor>(this, context);
  reactor->Start();
  return reactor.get();
}

grpc::ServerUnaryReactor* ReconstructionService::CreateSession(
    grpc::CallbackServerContext* context, const v1::CreateSessionRequest* request,
    v1::SessionInfo* response) {
  return FinishUnary(context, [&]() -> absl::Status {
    absl::StatusOr<std::string> identity = deps_.identify(*context);
    if (!identity.ok()) return identity.status();
    absl::StatusOr<std::shared_ptr<Session>> session =
        OpenSession(*context, *identity, request->config());
    if (!session.ok()) return session.status();
    *response = (*session)->Info(deps_.clock());
    context->AddInitialMetadata(kSessionIdMetadataKey, (*session)->id());
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* ReconstructionService::GetSession(grpc::CallbackServerContext* context,
                                                            const v1::GetSessionRequest* request,
                                                            v1::SessionInfo* response) {
  return FinishUnary(context, [&]() -> absl::Status {
    absl::StatusOr<std::string> identity = deps_.identify(*context);
    if (!identity.ok()) return identity.status();
    absl::StatusOr<std::shared_ptr<Session>> session = FindSession(*context, *identity);
    if (!session.ok()) return session.status();
    *response = (*session)->Info(deps_.clock());
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* ReconstructionService::ListSessions(
    grpc::CallbackServerContext* context, const v1::ListSessionsRequest* request,
    v1::ListSessionsResponse* response) {
  return FinishUnary(context, [&]() -> absl::Status {
    absl::StatusOr<std::string> identity = deps_.identify(*context);
    if (!identity.ok()) return identity.status();
    const absl::Time now = deps_.clock();
    for (const std::shared_ptr<Session>& session : registry_.OwnedBy(*identity)) {
      *response->add_sessions() = session->Info(now);
    }
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* ReconstructionService::CloseSession(
    grpc::CallbackServerContext* context, const v1::CloseSessionRequest* request,
    v1::CloseSessionResponse* response) {
  return FinishUnary(context, [&]() -> absl::Status {
    absl::StatusOr<std::string> identity = deps_.identify(*context);
    if (!identity.ok()) return identity.status();
    absl::StatusOr<std::string> id = RequiredSessionId(*context);
    if (!id.ok()) return id.status();
    absl::StatusOr<std::shared_ptr<Session>> session = registry_.Remove(*id, *identity);
    if (!session.ok()) return session.status();
    (*session)->Close(absl::AbortedError(
        absl::StrCat("session ", *id, " was closed by CloseSession while this stream was live")));
    *response->mutable_session() = (*session)->Info(deps_.clock());
    deps_.logger->info("event=session_closed session={} identity={} reason=close_session frames={}",
                       *id, *identity, response->session().frames_processed());
    return absl::OkStatus();
  });
}

grpc::ServerWriteReactor<v1::ModelChunk>* ReconstructionService::GetModel(
    grpc::CallbackServerContext* context, const v1::GetModelRequest* request) {
  auto reactor = std::make_shared<ModelReactor>();
  absl::StatusOr<std::shared_ptr<Session>> session = [&]() -> absl::StatusOr<std::shared_ptr<Session>> {
    absl::StatusOr<std::string> identity = deps_.identify(*context);
    if (!identity.ok()) return identity.status();
    return FindSession(*context, *identity);
  }();
  reactor->Start(std::move(session), limits_.model_chunk_bytes,
                 limits_.max_model_trajectory_points);
  return reactor.get();
}

grpc::ServerUnaryReactor* ReconstructionService::GetServerInfo(
    grpc::CallbackServerContext* context, const v1::GetServerInfoRequest* request,
    v1::ServerInfo* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  absl::StatusOr<std::string> identity = deps_.identify(*context);
  if (!identity.ok()) {
    reactor->Finish(ToGrpcStatus(identity.status()));
    return reactor;
  }
  response->set_version(deps_.version);
  for (const std::string& name : deps_.pipelines) response->add_pipelines(name);
  response->set_default_pipeline(deps_.default_pipeline);
  v1::Limits* limits = response->mutable_limits();
  limits->set_max_message_bytes(limits_.max_message_bytes);
  limits->set_max_image_width_px(limits_.max_image_width_px);
  limits->set_max_image_height_px(limits_.max_image_height_px);
  limits->set_max_sessions(limits_.max_sessions);
  limits->set_max_frames_in_flight(limits_.max_frames_in_flight);
  limits->set_idle_timeout_s(limits_.idle_timeout_s);
  limits->set_model_chunk_bytes(limits_.model_chunk_bytes);
  limits->set_max_model_trajectory_points(limits_.max_model_trajectory_points);
  limits->set_admission_target_utilization(limits_.admission_target_utilization);
  limits->set_admission_assumed_fps(limits_.admission_assumed_fps);
  const LoadSnapshot load = load_.Snapshot(absl::Now());
  v1::Load* l = response->mutable_load();
  l->set_sessions(load.sessions);
  l->set_frames_per_s(load.frames_per_s);
  l->set_worker_ms_per_frame(load.worker_ms_per_frame);
  l->set_latency_p99_ms(load.latency_p99_ms);
  l->set_demand(load.demand);
  l->set_capacity(load.capacity);
  l->set_spare_sessions(load.spare_sessions);
  l->set_measured(load.measured);
  limits->set_resume_window(limits_.resume_window);
  limits->set_first_message_timeout_s(limits_.first_message_timeout_s);
  limits->set_keepalive_time_s(limits_.keepalive_time_s);
  limits->set_keepalive_timeout_s(limits_.keepalive_timeout_s);
  response->set_authentication_enabled(deps_.authentication_enabled);
  response->set_identity(*identity);
  response->set_session_count(registry_.size());
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

void ReconstructionService::StartDrain() {
  draining_ = true;
  std::vector<std::shared_ptr<StreamReactor>> live;
  {
    std::lock_guard<std::mutex> lock(live_mu_);
    for (auto& [raw, weak] : live_) {
      if (std::shared_ptr<StreamReactor> reactor = weak.lock()) live.push_back(std::move(reactor));
    }
  }
  deps_.logger->info("event=drain_started streams={} sessions={}", live.size(), registry_.size());
  for (const std::shared_ptr<StreamReactor>& reactor : live) reactor->Drain();
}

int ReconstructionService::ReapIdleSessions() {
  std::vector<std::shared_ptr<Session>> expired = registry_.RemoveIdle(
      deps_.clock(), absl::Seconds(limits_.idle_timeout_s));
  for (const std::shared_ptr<Session>& session : expired) {
    session->Close(absl::AbortedError(absl::StrCat("session ", session->id(),
                                                   " expired after the idle timeout")));
    deps_.logger->info("event=session_closed session={} identity={} reason=idle_timeout",
                       session->id(), session->owner());
  }
  return static_cast<int>(expired.size());
}

int ReconstructionService::TimeOutUnopenedStreams() {
  std::vector<std::shared_ptr<StreamReactor>> live;
  {
    std::lock_guard<std::mutex> lock(live_mu_);
    for (auto& [raw, weak] : live_) {
      if (std::shared_ptr<StreamReactor> reactor = weak.lock()) live.push_back(std::move(reactor));
    }
  }
  const absl::Time now = deps_.clock();
  const absl::Duration limit = absl::Seconds(limits_.first_message_timeout_s);
  int timed_out = 0;
  for (const std::shared_ptr<StreamReactor>& reactor : live) {
    if (reactor->TimeOutIfUnopened(now, limit)) ++timed_out;
  }
  return timed_out;
}

void ReconstructionService::CloseAllSessions() {
  for (const std::shared_ptr<Session>& session : registry_.RemoveAll()) {
    session->Close(absl::UnavailableError(absl::StrCat(
        "the server is shutting down and its shutdown grace ran out: ", session->unwritten(),
        " accepted frames got no update; send the frames after the last update received to a "
        "new session")));
  }
}

}  // namespace haustra::server
