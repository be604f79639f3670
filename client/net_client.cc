#include "client/net_client.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <thread>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "proto/convert/convert.h"

namespace haustra::client {

absl::Status FromGrpc(const grpc::Status& status) {
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

std::string RandomUuid() {
  std::random_device device;
  uint8_t b[16];
  for (int i = 0; i < 16; i += 4) {
    const uint32_t r = device();
    for (int k = 0; k < 4; ++k) b[i + k] = static_cast<uint8_t>(r >> (8 * k));
  }
  b[6] = (b[6] & 0x0F) | 0x40;  // version 4
  b[8] = (b[8] & 0x3F) | 0x80;  // RFC 4122 variant
  return absl::StrFormat("%02x%02x%02x%02x-%02x%02x-%02x%02x-%02x%02x-%02x%02x%02x%02x%02x%02x",
                         b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10], b[11],
                         b[12], b[13], b[14], b[15]);
}

absl::StatusOr<v1::SessionConfig> MakeSessionConfig(const Camera& camera,
                                                    const std::optional<LightCalibration>& light,
                                                    const std::string& pipeline,
                                                    const std::string& depth_model,
                                                    const std::string& label) {
  v1::SessionConfig config;
  absl::StatusOr<v1::Camera> camera_proto = convert::ToProto(camera);
  if (!camera_proto.ok()) return camera_proto.status();
  *config.mutable_camera() = *std::move(camera_proto);
  if (light && light->known) *config.mutable_light() = convert::ToProto(*light);
  config.set_pipeline(pipeline);
  if (!depth_model.empty()) config.mutable_options()->set_depth_model(depth_model);
  config.set_label(label);
  return config;
}

namespace {

// Worth resuming: the connection was lost (UNAVAILABLE), or, right after a drop, the server had
// not yet seen the old stream end (FAILED_PRECONDITION: a second live stream) or had not yet
// confirmed the open that did reach it (ALREADY_EXISTS).
bool Retryable(const grpc::Status& status, bool after_drop) {
  switch (status.error_code()) {
    case grpc::StatusCode::UNAVAILABLE:
      return true;
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::ALREADY_EXISTS:
      return after_drop;
    default:
      return false;
  }
}

}  // namespace

// Another replica, or this one later, may take the session, under a new session id.
bool RefusedAtCapacity(const grpc::Status& status) {
  return status.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED &&
         absl::StrContains(status.error_message(), "at capacity");
}

StreamResult StreamSession(v1::Reconstruction::Stub* stub, const v1::SessionConfig& config,
                           int frame_count,
                           const std::function<absl::StatusOr<EncodedFrame>(int)>& frame_at,
                           const StreamOptions& options) {
  using Clock = std::chrono::steady_clock;
  StreamResult result;
  result.session_id = options.session_id.empty() ? RandomUuid() : options.session_id;
  result.sessions.push_back({result.session_id, 0});
  const Clock::time_point start = Clock::now();

  std::mutex mu;
  std::condition_variable cv;
  // Guarded by mu (shared by the writer and the reader of the current stream):
  std::map<int64_t, Clock::time_point> sent_at;
  std::map<int64_t, EncodedFrame> unacknowledged;  // sent, no update yet: resent after a resume
  std::map<int64_t, size_t> position;              // frame index -> its entry in result.updates
  std::optional<int64_t> last_received;
  bool session_exists = false;  // an `opened` arrived (or the server said the id exists)
  // Writer only (the writers of successive streams run one after the other):
  int next_source = 0;
  absl::Status source_error;

  double backoff_s = options.reconnect_backoff_s;
  for (int attempt = 0;; ++attempt) {
    grpc::ClientContext context;
    context.AddMetadata(kSessionIdKey, result.session_id);
    auto stream = stub->Stream(&context);
    bool resuming = false;
    {
      std::lock_guard<std::mutex> lock(mu);
      resuming = session_exists;
    }
    std::optional<int64_t> next_index;  // from `opened`; guarded by mu
    bool reader_done = false;           // guarded by mu
    // The server's window (SessionOpened.max_frames_in_flight; 0 = none): a frame is written
    // only while fewer than that many frames of this stream lack an update read here, so that
    // the server never works further ahead of this reader. Guarded by mu.
    int window = 0;
    int64_t stream_sent = 0, stream_received = 0;

    std::thread writer([&] {
      v1::StreamRequest first;
      if (resuming) {
        v1::ResumeSession* resume = first.mutable_resume();
        std::lock_guard<std::mutex> lock(mu);
        if (last_received) resume->set_last_received_index(*last_received);
      } else {
        *first.mutable_open()->mutable_config() = config;
      }
      if (!stream->Write(first)) return;
      // Frames only once the server has said which index it expects next.
      int64_t expected = 0;
      std::vector<EncodedFrame> resend;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv.wait(lock, [&] { return next_index.has_value() || reader_done; });
        if (!next_index) return;
        expected = *next_index;
        for (auto it = unacknowledged.lower_bound(expected); it != unacknowledged.end(); ++it)
          resend.push_back(it->second);
      }
      auto send = [&](const EncodedFrame& frame) {
        v1::StreamRequest request;
        v1::Frame* f = request.mutable_frame();
        f->set_image(frame.bytes);
        f->set_index(frame.index);
        f->set_timestamp_s(frame.timestamp_s);
        {
          std::unique_lock<std::mutex> lock(mu);
          cv.wait(lock, [&] { return reader_done || window <= 0 || stream_sent - stream_received < window; });
          if (reader_done) return false;
          ++stream_sent;
          sent_at[frame.index] = Clock::now();
        }
        if (!stream->Write(request)) return false;
        ++result.frames_sent;
        return true;
      };
      for (const EncodedFrame& frame : resend)
        if (!send(frame)) return;
      while (next_source < frame_count) {
        if (options.fps > 0.0) {
          std::this_thread::sleep_until(
              start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(next_source / options.fps)));
        }
        absl::StatusOr<EncodedFrame> frame = frame_at(next_source);
        if (absl::IsOutOfRange(frame.status())) break;  // end of a video
        if (!frame.ok()) {
          source_error = frame.status();
          context.TryCancel();
          return;
        }
        ++next_source;
        {
          // Kept until its update arrives, so that a frame lost with a connection is resent.
          std::lock_guard<std::mutex> lock(mu);
          unacknowledged[frame->index] = *frame;
        }
        if (!send(*frame)) return;
      }
      stream->WritesDone();
    });

    v1::StreamResponse response;
    while (stream->Read(&response)) {
      if (response.has_opened()) {
        std::lock_guard<std::mutex> lock(mu);
        next_index = response.opened().next_frame_index();
        window = response.opened().max_frames_in_flight();
        session_exists = true;
        cv.notify_all();
        continue;
      }
      const int64_t index = response.update().index();
      const Clock::time_point now = Clock::now();
      double latency_ms = 0.0;
      std::optional<size_t> seen;
      {
        std::lock_guard<std::mutex> lock(mu);
        auto it = sent_at.find(index);
        if (it != sent_at.end()) {
          latency_ms = std::chrono::duration<double, std::milli>(now - it->second).count();
          sent_at.erase(it);
        }
        unacknowledged.erase(index);
        ++stream_received;
        cv.notify_all();
        last_received = std::max(last_received.value_or(index), index);
        if (auto p = position.find(index); p != position.end()) seen = p->second;
        else position[index] = result.updates.size();
      }
      if (seen) {  // delivered again after a resume: keep the last one
        result.updates[*seen] = std::move(*response.mutable_update());
        continue;
      }
      if (options.on_update) options.on_update(response.update(), latency_ms);
      result.latency_ms.push_back(latency_ms);
      result.updates.push_back(std::move(*response.mutable_update()));
    }
    {
      std::lock_guard<std::mutex> lock(mu);
      reader_done = true;
      cv.notify_all();
    }
    writer.join();
    result.status = stream->Finish();
    if (!source_error.ok()) {
      result.status = grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                                   absl::StrCat("reading the source: ", source_error.message()));
      break;
    }
    if (result.status.ok() || attempt >= options.max_reconnects) break;
    const bool lost = resuming && result.status.error_code() == grpc::StatusCode::NOT_FOUND;
    bool opened_before;
    {
      std::lock_guard<std::mutex> lock(mu);
      opened_before = session_exists;
    }
    if (!opened_before && RefusedAtCapacity(result.status)) {
      if (!options.reopen_refused_session) break;
      // Never opened: the same frames under a new id (a balancer hashing on the id sends it to
      // another replica).
      result.session_id = RandomUuid();
      result.sessions.back().session_id = result.session_id;
      if (options.on_refused) options.on_refused(result.status, result.session_id);
    } else if (lost) {
      if (!options.reopen_lost_session) break;
      const std::string lost_id = result.session_id;
      result.session_id = RandomUuid();
      int64_t first_index = next_source;
      {
        std::lock_guard<std::mutex> lock(mu);
        session_exists = false;
        if (!unacknowledged.empty()) first_index = unacknowledged.begin()->first;
      }
      result.sessions.push_back({result.session_id, first_index});
      if (options.on_new_session) options.on_new_session(lost_id, result.session_id, first_index);
    } else if (!Retryable(result.status, attempt > 0)) {
      break;
    }
    if (result.status.error_code() == grpc::StatusCode::ALREADY_EXISTS) {
      std::lock_guard<std::mutex> lock(mu);
      session_exists = true;  // an earlier open reached the server; its answer was lost
    }
    ++result.reconnects;
    if (options.on_reconnect) options.on_reconnect(result.status, result.reconnects);
    std::this_thread::sleep_for(std::chrono::duration<double>(backoff_s));
    backoff_s = std::min(2.0 * backoff_s, 8.0);
  }
  for (const auto& [index, frame] : unacknowledged) result.missing_indices.push_back(index);
  result.elapsed_s = std::chrono::duration<double>(Clock::now() - start).count();
  return result;
}

absl::StatusOr<std::unique_ptr<v1::Reconstruction::Stub>> ConnectReconstruction(
    const std::string& server, const ClientSecurityOptions& security) {
  grpc::ChannelArguments channel_args;
  channel_args.SetMaxReceiveMessageSize(-1);
  channel_args.SetMaxSendMessageSize(-1);
  // Keepalive during calls: a server that vanished without closing the connection (network
  // drop, kill -9 behind a balancer) is noticed within 15 s, and the stream ends UNAVAILABLE,
  // ready for a resume. 10 s is above the 5 s the server accepts (haustra.proto, Sessions).
  channel_args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, 10000);
  channel_args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 5000);
  channel_args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
      CreateChannel(server, WithEnvironmentFallbacks(security), channel_args);
  if (!channel.ok()) return channel.status();
  return v1::Reconstruction::NewStub(*channel);
}

absl::StatusOr<ReconstructionModel> FetchModel(v1::Reconstruction::Stub* stub,
                                               const std::string& session_id) {
  grpc::ClientContext context;
  context.AddMetadata(kSessionIdKey, session_id);
  auto reader = stub->GetModel(&context, v1::GetModelRequest());
  std::vector<v1::ModelChunk> chunks;
  v1::ModelChunk chunk;
  while (reader->Read(&chunk)) chunks.push_back(std::move(chunk));
  grpc::Status status = reader->Finish();
  if (!status.ok()) return FromGrpc(status);
  return convert::FromChunks(chunks);
}

absl::Status CloseSession(v1::Reconstruction::Stub* stub, const std::string& session_id) {
  grpc::ClientContext context;
  context.AddMetadata(kSessionIdKey, session_id);
  v1::CloseSessionResponse response;
  return FromGrpc(stub->CloseSession(&context, v1::CloseSessionRequest(), &response));
}

absl::StatusOr<bool> IsServing(const std::shared_ptr<grpc::Channel>& channel,
                               const std::string& service, double timeout_s) {
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000)));
  context.set_wait_for_ready(true);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(service);
  grpc::health::v1::HealthCheckResponse response;
  grpc::Status status = stub->Check(&context, request, &response);
  if (!status.ok()) return FromGrpc(status);
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING;
}

}  // namespace haustra::client
