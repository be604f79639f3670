// A colon fold's ridge ring in a world frame: the one shape that the pipeline's model, the
// folds.json files (ground truth and reconstructions) and the evaluation share.
#pragma once

#include <cstdint>

#include "core/common/geometry.h"

namespace haustra {

struct FoldRing {
  // The fold's label: the registry label (0#, 1#, ...) of a reconstruction, the fold id of
  // ground truth (folds.json "id").
  int label = 0;
  // Ridge polyline in the world frame (mm), points in order around the lumen.
  Points3d points_world_mm;
  // Length of the ring (mm): PolylineLength(points_world_mm, closed) unless a file stored it.
  double circumference_mm = 0.0;
  // A ring around the lumen (true) or an open, partial one (false).
  bool closed = false;
  // Frame indices of the first and last observation; -1 = unknown (ground truth).
  int64_t first_frame = -1;
  int64_t last_frame = -1;
  // Observations fused into the ring (0 = unknown / ground truth).
  int observations = 0;
  // How far the ring is to be trusted, [0, 1]; -1 = unknown (ground truth). A reconstruction's
  // (FusionOptions, RingConfidence): its observations' agreement times a saturating count.
  double confidence = -1.0;
};

}  // namespace haustra
