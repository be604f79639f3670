// What a session reported for each frame, as far as the front-end and pose-confidence metrics
// need it (lumen, pose, the pipeline's own timing), and its reader from frames.jsonl: one JSON object per
// processed frame, the proto3 JSON form of haustra.v1.FrameUpdate that `haustra eval` and
// `haustra replay` write (client/results_writer.h). Only the keys below are read; unknown keys
// are ignored, so any writer of those keys can be scored.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <cstdint>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "absl/status/statusor.h"

namespace haustra::eval {

// The pipeline's per-frame total (FrameResult::timings), which leaves decoding out.
inline constexpr char kTotalStage[] = "total";

struct FrameRecord {
  double timestamp_s = 0.0;                                  // "timestamp_s"
  bool lumen_found = false;                                  // "lumen": {"found"}
  Eigen::Vector2d lumen_centre_px = Eigen::Vector2d::Zero();  // "lumen": {"centre_px": {x, y}}
  bool has_pose = false;                                     // "has_pose"
  int64_t index = 0;            // "index" (the client's frame index)
  int64_t reference_index = 0;  // "reference_index"
  // "ref_from_frame": {"m": 16 values, row-major}, when present with 16 values.
  std::optional<Eigen::Isometry3d> ref_from_frame;
  double pose_confidence = 0.0;  // "pose_confidence"
  double travel_distance_mm = 0.0;      // "travel_distance_mm"
  double distance_from_start_mm = 0.0;  // "distance_from_start_mm"
  std::optional<double> total_ms;  // "timings": [{"stage": "total", "ms"}], when present
};

// Blank lines are skipped; a line that is not a JSON object, or a key of the wrong type, is an
// InvalidArgument error naming the file and line. A missing key takes the proto3 default
// (false / 0), except timestamp_s, which is required. Records in file order.
absl::StatusOr<std::vector<FrameRecord>> ReadFramesJsonl(const std::string& path);

}  // namespace haustra::eval
