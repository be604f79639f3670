// The one place where haustra.v1 messages meet core types. Conversions are lossless for every
// field both sides have (doubles copied bit for bit), so that a FrameResult sent through the
// server and converted back equals the one the core produced.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <google/protobuf/arena.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/pipeline/reconstructor.h"
#include "haustra/v1/haustra.pb.h"

namespace haustra::convert {

// Transforms: 4 x 4 row-major.
v1::Transform ToProto(const Eigen::Isometry3d& a_from_b);
// INVALID_ARGUMENT unless exactly 16 values with a last row of 0 0 0 1.
absl::StatusOr<Eigen::Isometry3d> FromProto(const v1::Transform& transform);

// Camera, with its mask as PNG bytes.
absl::StatusOr<v1::Camera> ToProto(const Camera& camera);
absl::StatusOr<Camera> FromProto(const v1::Camera& camera);

v1::LightCalibration ToProto(const LightCalibration& light);
// Always known = true (absence of the message means unknown); gamma and albedo 0 mean 1.
// INVALID_ARGUMENT naming the field when the calibration is unusable (LightCalibration::Validate).
absl::StatusOr<LightCalibration> FromProto(const v1::LightCalibration& light);

v1::PipelineOptions ToProto(const PipelineOptions& options);
// Unset fields take PipelineOptions' defaults; validated.
absl::StatusOr<PipelineOptions> FromProto(const v1::PipelineOptions& options);

v1::FrameStatus ToProto(FrameStatus status);
v1::MotionSource ToProto(MotionSource source);
v1::MotionFailure ToProto(MotionFailure failure);
v1::ReferenceReason ToProto(ReferenceReason reason);
// Values this build does not know (a newer peer's) read as none.
MotionSource MotionSourceFromProto(v1::MotionSource source);
MotionFailure MotionFailureFromProto(v1::MotionFailure failure);
ReferenceReason ReferenceReasonFromProto(v1::ReferenceReason reason);

// A core FrameResult as the update the server sends.
v1::FrameUpdate ToProto(const FrameResult& result);
// The update of a frame that could not be processed (FRAME_STATUS_ERROR).
v1::FrameUpdate ErrorUpdate(int64_t index, double timestamp_s, const absl::Status& error);
// Back to core types. FRAME_STATUS_ERROR has no core equivalent: it becomes kBadImage with the
// error's message.
absl::StatusOr<FrameResult> FromProto(const v1::FrameUpdate& update);

// proto3 JSON of an update on one line (snake_case field names, default values printed): the
// format of frames.jsonl for both `haustra eval` and `haustra replay`.
std::string ToJsonLine(const v1::FrameUpdate& update);
inline std::string ToJsonLine(const FrameResult& result) { return ToJsonLine(ToProto(result)); }

// A GetModel answer: its chunks and the arena they are built on (tens of thousands of trajectory
// messages, allocated from a few blocks and released at once).
struct ModelChunks {
  std::unique_ptr<google::protobuf::Arena> arena;
  std::vector<v1::ModelChunk*> chunks;  // on *arena
};

// The accumulated model in chunks of about max_chunk_bytes each (at least one fold or
// trajectory point per chunk); the first chunk carries the header. At most
// max_trajectory_points poses (0: all): beyond, every k-th and the last
// (ModelHeader.trajectory_stride = k).
ModelChunks ToChunks(const ReconstructionModel& model, const std::string& session_id,
                     int64_t next_frame_index, int64_t max_chunk_bytes,
                     int64_t max_trajectory_points = 0);
// Concatenates chunks back into a model; checks the header's totals.
absl::StatusOr<ReconstructionModel> FromChunks(const std::vector<v1::ModelChunk>& chunks);

// A model's fold and pose, and a transform, filled into *out (which may live on an arena).
void ToProto(const Eigen::Isometry3d& a_from_b, v1::Transform* out);
void ToProto(const RegisteredFold& fold, v1::RegisteredFold* out);
void ToProto(const TrajectoryPoint& point, v1::TrajectoryPoint* out);

}  // namespace haustra::convert
