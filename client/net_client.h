// Client side of haustra.v1 for the CLI: a session stream with pacing and latency measurement,
// the model download, closing, and gRPC health checks.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/pipeline/reconstructor.h"
#include "haustra/v1/haustra.grpc.pb.h"

namespace haustra::client {

inline constexpr char kSessionIdKey[] = "haustra-session-id";

// A random UUID (version 4) from the operating system's CSPRNG: the client-chosen session id.
std::string RandomUuid();

// One frame exactly as stored (PNG / JPEG bytes).
struct EncodedFrame {
  std::string bytes;
  int64_t index = 0;
  double timestamp_s = 0.0;
};

absl::StatusOr<v1::SessionConfig> MakeSessionConfig(const Camera& camera,
                                                    const std::optional<LightCalibration>& light,
                                                    const std::string& pipeline,
                                                    const std::string& depth_model,
                                                    const std::string& label);

struct StreamOptions {
  double fps = 0.0;  // 0: send as fast as flow control lets frames through
  // Called from the reader thread for every update, with its latency (send to receive).
  std::function<void(const v1::FrameUpdate& update, double latency_ms)> on_update;
};

struct StreamResult {
  grpc::Status status;
  std::string session_id;
  std::vector<v1::FrameUpdate> updates;  // in arrival order
  std::vector<double> latency_ms;        // one per update
  int64_t frames_sent = 0;
  double elapsed_s = 0.0;
};

// Opens a session (id: a random UUID) and streams frame_count frames from frame_at, then
// half-closes and waits for the last update.
StreamResult StreamSession(v1::Reconstruction::Stub* stub, const v1::SessionConfig& config,
                           int frame_count,
                           const std::function<absl::StatusOr<EncodedFrame>(int)>& frame_at,
                           const StreamOptions& options);

absl::StatusOr<ReconstructionModel> FetchModel(v1::Reconstruction::Stub* stub,
                                               const std::string& session_id);
absl::Status CloseSession(v1::Reconstruction::Stub* stub, const std::string& session_id);

// SERVING for `service` ("" = the server)? Errors for unreachable servers.
absl::StatusOr<bool> IsServing(const std::shared_ptr<grpc::Channel>& channel,
                               const std::string& service, double timeout_s);

absl::Status FromGrpc(const grpc::Status& status);

}  // namespace haustra::client
