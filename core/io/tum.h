// TUM trajectories: one pose per line, "timestamp tx ty tz qx qy qz qw" (world_from_cam, mm).
#pragma once

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/io/sequence.h"

namespace haustra::io {

// '#' lines and blank lines are skipped; a malformed line or a non-unit quaternion
// (|norm - 1| > 1e-3) is an error naming the file and line number. Lines are returned in file
// order (timestamps are not required to increase: evaluation matches them to frames by value).
absl::StatusOr<std::vector<PoseStamped>> ReadTum(const std::string& path);
// header_comment lines are written first, each prefixed with "# ". Timestamps with 9 decimals,
// the rest with 17 significant digits (exact round trip), qw >= 0.
absl::Status WriteTum(const std::string& path, const std::vector<PoseStamped>& poses,
                      const std::vector<std::string>& header_comments = {});

}  // namespace haustra::io
