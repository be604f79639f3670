#include "client/net_client.h"

#include <chrono>
#include <map>
#include <mutex>
#include <random>
#include <thread>
#include <utility>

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

StreamResult StreamSession(v1::Reconstruction::Stub* stub, const v1::SessionConfig& config,
                           int frame_count,
                           const std::function<absl::StatusOr<EncodedFrame>(int)>& frame_at,
                           const StreamOptions& options) {
  using Clock = std::chrono::steady_clock;
  StreamResult result;
  result.session_id = RandomUuid();
  grpc::ClientContext context;
  context.AddMetadata(kSessionIdKey, result.session_id);
  auto stream = stub->Stream(&context);
  const Clock::time_point start = Clock::now();

  std::mutex mu;
  std::map<int64_t, Clock::time_point> sent_at;  // guarded by mu
  absl::Status source_error;                     // written by the writer only

  std::thread writer([&] {
    v1::StreamRequest open;
    *open.mutable_open()->mutable_config() = config;
    if (!stream->Write(open)) return;
    for (int i = 0; i < frame_count; ++i) {
      if (options.fps > 0.0) {
        std::this_thread::sleep_until(
            start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(i / options.fps)));
      }
      absl::StatusOr<EncodedFrame> frame = frame_at(i);
      if (absl::IsOutOfRange(frame.status())) break;  // end of a video
      if (!frame.ok()) {
        source_error = frame.status();
        context.TryCancel();
        return;
      }
      v1::StreamRequest request;
      v1::Frame* f = request.mutable_frame();
      f->set_image(std::move(frame->bytes));
      f->set_index(frame->index);
      f->set_timestamp_s(frame->timestamp_s);
      {
        std::lock_guard<std::mutex> lock(mu);
        sent_at[frame->index] = Clock::now();
      }
      if (!stream->Write(request)) return;
      ++result.frames_sent;
    }
    stream->WritesDone();
  });

  v1::StreamResponse response;
  while (stream->Read(&response)) {
    if (response.has_opened()) continue;
    const Clock::time_point now = Clock::now();
    double latency_ms = 0.0;
    {
      std::lock_guard<std::mutex> lock(mu);
      auto it = sent_at.find(response.update().index());
      if (it != sent_at.end()) {
        latency_ms = std::chrono::duration<double, std::milli>(now - it->second).count();
        sent_at.erase(it);
      }
    }
    if (options.on_update) options.on_update(response.update(), latency_ms);
    result.latency_ms.push_back(latency_ms);
    result.updates.push_back(std::move(*response.mutable_update()));
  }
  writer.join();
  result.status = stream->Finish();
  if (!source_error.ok()) {
    result.status = grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                                 absl::StrCat("reading the source: ", source_error.message()));
  }
  result.elapsed_s = std::chrono::duration<double>(Clock::now() - start).count();
  return result;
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
