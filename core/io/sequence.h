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
  Points3d points_world_mm;                // ridge polyline, in order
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
// frames.csv, when present, must list every file of frames/ once (index 0..n-1, the file
// column may be "frames/000000.png" or "000000.png") with increasing timestamps.
absl::StatusOr<Sequence> ReadSequence(const std::string& dir);

// Decodes one frame as stored (8-bit gray or BGR), checking its size against the camera.
absl::StatusOr<cv::Mat> ReadFrame(const Sequence& seq, int index);

// Ground-truth ray-distance map in mm (CV_32F, 0 = unknown), when gt/depth has it: the file
// with the frame's stem (gt/depth/000003.png for frames/000003.jpg), else gt/depth/NNNNNN.png.
absl::StatusOr<cv::Mat> ReadGtDepth(const Sequence& seq, int index);

// Single files.
// camera.yaml: model, image_width, image_height, K, D, optional fov_deg and mask. The mask path
// is resolved relative to the yaml's folder; nonzero = valid (a .jpg mask: > 127). Any
// cv::Exception becomes InvalidArgument naming the file.
absl::StatusOr<Camera> ReadCameraYaml(const std::string& path);  // mask resolved next to it
// Writes camera.yaml; when the camera has a mask it is also written as an 8-bit PNG next to the
// yaml under mask_file ("mask.png" when mask_file is empty). fov_deg is written only when the
// camera's field of view came from a file (Camera::has_explicit_fov).
absl::Status WriteCameraYaml(const std::string& path, const Camera& camera,
                             const std::string& mask_file = "");
// light.yaml (OpenCV FileStorage YAML), our keys:
//   C                required, > 0: the brightness-to-depth constant (LightCalibration::c)
//   gamma            optional, default 1, > 0: stored gray = linear^(1/gamma)
//   light_offset_mm  optional, default [0, 0, 0]: light position in camera coordinates
//   albedo           optional, default 1, > 0
// The result has known = true.
absl::StatusOr<LightCalibration> ReadLightYaml(const std::string& path);
absl::Status WriteLightYaml(const std::string& path, const LightCalibration& light);
// TUM "timestamp tx ty tz qx qy qz qw" (world_from_cam, mm); '#' lines and blank lines are
// skipped; a malformed line or a non-unit quaternion (|norm - 1| > 1e-3) is an error naming the
// file and line number. Lines are returned in file order (timestamps are not required to
// increase: evaluation matches them to frames by value).
absl::StatusOr<std::vector<PoseStamped>> ReadTum(const std::string& path);
// header_comment lines are written first, each prefixed with "# ".
absl::Status WriteTum(const std::string& path, const std::vector<PoseStamped>& poses,
                      const std::vector<std::string>& header_comments = {});
// folds.json: top-level units ("mm" if present), frame (default "world"), scale ("metric" |
// "relative", default "metric"), folds[] with points_world (required), id (default: position),
// circumference_mm, closed (default true), first_frame, last_frame (optional).
absl::StatusOr<FoldSet> ReadFoldsJson(const std::string& path);
absl::Status WriteFoldsJson(const std::string& path, const FoldSet& folds);

// Writes a whole sequence folder. The writer is used by the phantom renderer: create it,
// add frames in order, then Finish().
class SequenceWriter {
 public:
  struct Options {
    std::string frame_extension = ".png";  // ".png" or ".jpg"
    int jpeg_quality = 90;                 // 0..100, for ".jpg"
    absl::Status Validate() const;
  };
  static absl::StatusOr<SequenceWriter> Create(const std::string& dir, const Camera& camera,
                                               const SequenceInfo& info, const Options& options);
  // Adds one frame (8-bit gray or BGR) with its timestamp (strictly increasing); optional GT
  // pose (all frames or none) and depth (CV_32F ray distance in mm, stored in 1/100 mm:
  // beyond 655.35 mm it is clipped, <= 0 or NaN is written as 0 = unknown).
  absl::Status AddFrame(const cv::Mat& image, double timestamp_s,
                        const std::optional<Eigen::Isometry3d>& world_from_cam = std::nullopt,
                        const cv::Mat& depth_mm = cv::Mat());
  absl::Status SetLight(const LightCalibration& light);
  absl::Status SetGtFolds(const FoldSet& folds);
  // Create() writes camera.yaml (+ mask.png) at once and refuses a folder whose frames/ is not
  // empty; SetLight / SetGtFolds write light.yaml / gt/folds.json when called.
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
