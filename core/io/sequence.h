// Sequence folders on disk, exactly as ../shared/docs/sequence-format.md lays them out.
// Readers accept any conforming sequence and reject a broken one with an error that names the
// file and the problem; writers produce what the readers read.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/geometry.h"
#include "core/common/light.h"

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

struct Fold {
  int id = 0;
  Points3d points_world_mm;              // ridge polyline, in order
  std::optional<double> circumference_mm;  // as stored; else PolylineLength(points, closed)
  bool closed = true;
  std::optional<int> first_frame, last_frame;  // optional keys of reconstructed folds
};

struct FoldSet {
  std::string frame = "world";
  std::string scale = "metric";  // "metric" or "relative" (reconstructions); GT is metric
  std::vector<Fold> folds;
};

struct SequenceInfo {
  std::string name;
  double fps = 5.0;
  std::string source;
  std::string notes;
};

// A sequence folder's metadata (frames are read on demand with ReadFrame).
struct Sequence {
  std::string dir;
  Camera camera;
  SequenceInfo info;
  std::vector<FrameEntry> frames;
  std::optional<LightCalibration> light;  // light.yaml, when present
  // Ground truth (gt/), when present.
  std::optional<std::vector<PoseStamped>> gt_poses;  // one per frame, frame order
  std::optional<FoldSet> gt_folds;
  bool has_gt_depth = false;
};

// Reads camera.yaml, sequence.yaml, frames/ (or frames.csv), light.yaml and gt/.
absl::StatusOr<Sequence> ReadSequence(const std::string& dir);

// Decodes one frame as stored (8-bit gray or BGR), checking its size against the camera.
absl::StatusOr<cv::Mat> ReadFrame(const Sequence& seq, int index);

// Ground-truth ray-distance map in mm (CV_32F, 0 = unknown), when gt/depth has it.
absl::StatusOr<cv::Mat> ReadGtDepth(const Sequence& seq, int index);

// Single files.
absl::StatusOr<Camera> ReadCameraYaml(const std::string& path);  // mask resolved next to it
absl::Status WriteCameraYaml(const std::string& path, const Camera& camera,
                             const std::string& mask_file = "");
absl::StatusOr<LightCalibration> ReadLightYaml(const std::string& path);
absl::Status WriteLightYaml(const std::string& path, const LightCalibration& light);
absl::StatusOr<std::vector<PoseStamped>> ReadTum(const std::string& path);
// header_comment lines are written first, each prefixed with "# ".
absl::Status WriteTum(const std::string& path, const std::vector<PoseStamped>& poses,
                      const std::vector<std::string>& header_comments = {});
absl::StatusOr<FoldSet> ReadFoldsJson(const std::string& path);
absl::Status WriteFoldsJson(const std::string& path, const FoldSet& folds);

// Writes a whole sequence folder. The writer is used by the phantom renderer: create it,
// add frames in order, then Finish().
class SequenceWriter {
 public:
  struct Options {
    std::string frame_extension = ".png";  // ".png" or ".jpg"
    int jpeg_quality = 90;                 // 0..100, for ".jpg"
  };
  static absl::StatusOr<SequenceWriter> Create(const std::string& dir, const Camera& camera,
                                               const SequenceInfo& info, const Options& options);
  // Adds one frame (8-bit gray or BGR) with its timestamp; optional GT pose and depth (mm).
  absl::Status AddFrame(const cv::Mat& image, double timestamp_s,
                        const std::optional<Eigen::Isometry3d>& world_from_cam = std::nullopt,
                        const cv::Mat& depth_mm = cv::Mat());
  absl::Status SetLight(const LightCalibration& light);
  absl::Status SetGtFolds(const FoldSet& folds);
  absl::Status Finish();  // writes frames.csv, sequence.yaml, gt/poses.txt

 private:
  std::string dir_;
  Options options_;
  SequenceInfo info_;
  Camera camera_;
  std::vector<FrameEntry> frames_;
  std::vector<PoseStamped> poses_;
  bool any_pose_ = false;
};

}  // namespace haustra::io
