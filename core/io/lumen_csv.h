// gt/lumen.csv: where the lumen lies in each frame (the ground truth of the lumen detector).
//
//   index,u_px,v_px,in_view,ahead_mm
//   0,167.54,159.5,1,150.0
//
// One row per frame that has truth (frames not listed have none): index = the frame's position
// in frame order; (u_px, v_px) = the projection of the centreline point ahead_mm further along
// the tube than the camera (the lumen's far darkness lies around it), pixel (0, 0) = the centre
// of the top-left pixel; in_view = 1 when that point is in front of the camera and inside its
// field of view, else 0 (u_px, v_px are then not used and may be "nan"). ahead_mm is 150 unless
// the tube ended sooner. Written by the phantom renderer (synth::RenderSequence) and by
// ../shared/tools/blender/lumen_truth.py.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace haustra::io {

struct LumenTruth {
  int index = 0;                                      // frame index (0-based)
  Eigen::Vector2d centre_px = Eigen::Vector2d::Zero();  // where the lumen's centre projects
  bool in_view = false;                               // in front of the camera and in its view
  double ahead_mm = 150.0;                            // along the centreline from the camera
};

// The header line is optional; when present it names the columns (any order; index, u_px, v_px
// and in_view required, ahead_mm optional), without it the columns are in the order above.
// Blank lines and lines starting with '#' are skipped. Errors (InvalidArgument, naming the file
// and line): a malformed line, in_view other than 0 / 1, a non-finite u_px / v_px where
// in_view = 1, a negative or repeated index. Rows are returned in file order.
absl::StatusOr<std::vector<LumenTruth>> ReadLumenCsv(const std::string& path);
// Writes the header and one row per entry (2 decimals for pixels, 1 for ahead_mm; "nan" for the
// pixels of an entry out of view whose projection is not finite).
absl::Status WriteLumenCsv(const std::string& path, const std::vector<LumenTruth>& rows);

}  // namespace haustra::io
