// The value types of a sequence folder (../shared/docs/sequence-format.md): its frames, poses,
// fold rings and metadata. Each file format has its own reader and writer beside this header:
// camera_yaml.h, light_yaml.h, tum.h, folds_json.h, lumen_csv.h, sequence_reader.h,
// sequence_writer.h.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/common/camera.h"
#include "core/common/fold_ring.h"
#include "core/common/geometry.h"
#include "core/common/light.h"
#include "core/io/lumen_csv.h"

namespace haustra::io {

struct FrameEntry {
  int index = 0;             // position in frame order (0-based)
  double timestamp_s = 0.0;  // frames.csv, else index / fps
  std::string file;          // path relative to the sequence folder, e.g. "frames/000000.png"
};

struct PoseStamped {
  double timestamp_s = 0.0;
  Eigen::Isometry3d world_from_cam = Eigen::Isometry3d::Identity();  // mm
};

// A set of fold rings as folds.json holds it (ground truth or a reconstruction).
struct FoldSet {
  std::string frame = "world";
  std::string scale = "metric";  // "metric" or "relative" (reconstructions); GT is metric
  std::vector<FoldRing> folds;
};

struct SequenceInfo {
  std::string name;
  double fps = 5.0;
  std::string source;
  std::string notes;
};

// A sequence folder's metadata (frames are read on demand with ReadFrame, sequence_reader.h).
struct Sequence {
  std::string dir;
  Camera camera;
  SequenceInfo info;
  std::vector<FrameEntry> frames;
  std::optional<LightCalibration> light;  // light.yaml, when present
  // Ground truth (gt/), when present.
  std::optional<std::vector<PoseStamped>> gt_poses;  // one per frame, frame order
  std::optional<FoldSet> gt_folds;
  std::optional<std::vector<LumenTruth>> gt_lumen;  // gt/lumen.csv, rows in file order
  bool has_gt_depth = false;
};

}  // namespace haustra::io
