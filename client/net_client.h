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
#include "client/credentials.h"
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
  std::string session_id;  // the id to open; empty = a random UUID
  double fps = 0.0;  // 0: send as fast as flow control lets frames through
  // Called from the reader thread for every update (once per frame index, also across a
  // resume), with its latency (last send to receive).
  std::function<void(const v1::FrameUpdate& update, double latency_ms)> on_update;
  // Called when a dropped stream is about to be resumed (attempt counts from 1).
  std::function<void(const grpc::Status& dropped, int attempt)> on_reconnect;
  // A stream that ends with UNAVAILABLE (connection lost, server restarting behind a balancer)
  // is resumed this many times at most: `resume` with the session id and the last update
  // received, then the frames from the server's next_frame_index on (frames sent but never
  // accepted are sent again). 0 = no reconnection.
  int max_reconnects = 0;
  // Wait before the first reconnection; doubled after each failed attempt, up to 8 s.
  double reconnect_backoff_s = 0.5;
  // When a resume finds the session gone (NOT_FOUND: the server restarted or expired it), open
  // a new session (a new random id) and go on with the frames that have no update yet; each
  // counts as a reconnection. The new session starts its own world frame (its first frame).
  // false: stop with the NOT_FOUND.
  bool reopen_lost_session = true;
  // Called when a new session replaces a lost one, with the new id and its first frame index.
  std::function<void(const std::string& lost_id, const std::string& new_id, int64_t first_index)>
      on_new_session;
  // Called when the server refused to open the session because it is at capacity (admission
  // control, RESOURCE_EXHAUSTED); the frames go again, after the backoff, under new_id (a
  // balancer that hashes on the id sends it to another replica). Counts as a reconnect.
  std::function<void(const grpc::Status& refused, const std::string& new_id)> on_refused;
  // False: a session refused at capacity is not asked again (StreamResult.status says so).
  bool reopen_refused_session = true;
};

// Whether the server refused to open a session because it is at capacity (admission control).
bool RefusedAtCapacity(const grpc::Status& status);

// One session of a stream's frames.
struct SessionSpan {
  std::string session_id;
  int64_t first_index = 0;  // the first frame sent to it
};

struct StreamResult {
  grpc::Status status;
  std::string session_id;           // the last session
  std::vector<SessionSpan> sessions;  // every session, in order (more than one after a reopen)
  // Frames taken from the source whose update never arrived (sent and lost with a failure, or
  // not accepted), in index order.
  std::vector<int64_t> missing_indices;
  std::vector<v1::FrameUpdate> updates;  // one per frame index, in arrival order
  std::vector<double> latency_ms;        // one per update
  int64_t frames_sent = 0;               // resent frames count again
  int reconnects = 0;                    // streams resumed after a drop
  double elapsed_s = 0.0;
};

// Opens a session (id: a random UUID) and streams frame_count frames from frame_at, then
// half-closes and waits for the last update; resumes after a drop (StreamOptions).
StreamResult StreamSession(v1::Reconstruction::Stub* stub, const v1::SessionConfig& config,
                           int frame_count,
                           const std::function<absl::StatusOr<EncodedFrame>(int)>& frame_at,
                           const StreamOptions& options);

// A Reconstruction stub on a channel to `server` (TLS, tokens: `security` with the environment's
// fallbacks). No message size limit on the client's side: the server enforces its own.
absl::StatusOr<std::unique_ptr<v1::Reconstruction::Stub>> ConnectReconstruction(
    const std::string& server, const ClientSecurityOptions& security);

absl::StatusOr<ReconstructionModel> FetchModel(v1::Reconstruction::Stub* stub,
                                               const std::string& session_id);
absl::Status CloseSession(v1::Reconstruction::Stub* stub, const std::string& session_id);

// SERVING for `service` ("" = the server)? Errors for unreachable servers.
absl::StatusOr<bool> IsServing(const std::shared_ptr<grpc::Channel>& channel,
                               const std::string& service, double timeout_s);

absl::Status FromGrpc(const grpc::Status& status);

}  // namespace haustra::client
