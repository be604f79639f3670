// Writing a whole sequence folder (../shared/docs/sequence-format.md): the one writer of
// sequences, used by the phantom renderer (synth::RenderSequence) and the tests. What it
// writes, ReadSequence (sequence_reader.h) reads back.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/io/sequence.h"

namespace haustra::io {

// Create it, add frames in order, then Finish().
class SequenceWriter {
 public:
  struct Options {
    std::string frame_extension = ".png";  // ".png" or ".jpg"
    int jpeg_quality = 90;                 // 0..100, for ".jpg"
    absl::Status Validate() const;
  };
  // Writes camera.yaml (+ mask.png) at once; refuses a folder whose frames/ is not empty.
  static absl::StatusOr<SequenceWriter> Create(const std::string& dir, const Camera& camera,
                                               const SequenceInfo& info, const Options& options);
  // Adds one frame (8-bit gray or BGR) with its timestamp (strictly increasing); optional GT
  // pose (all frames or none) and depth (CV_32F ray distance in mm, stored in 1/100 mm:
  // beyond 655.35 mm it is clipped, <= 0 or NaN is written as 0 = unknown).
  absl::Status AddFrame(const cv::Mat& image, double timestamp_s,
                        const std::optional<Eigen::Isometry3d>& world_from_cam = std::nullopt,
                        const cv::Mat& depth_mm = cv::Mat());
  absl::Status SetLight(const LightCalibration& light);  // writes light.yaml
  absl::Status SetGtFolds(const FoldSet& folds);         // writes gt/folds.json
  absl::Status SetGtLumen(const std::vector<LumenTruth>& rows);  // writes gt/lumen.csv
  absl::Status Finish();  // writes frames.csv, sequence.yaml, gt/poses.txt

 private:
  absl::Status CheckFrame(const cv::Mat& image, double timestamp_s, bool has_pose,
                          const cv::Mat& depth_mm) const;
  absl::Status WriteDepth(const cv::Mat& depth_mm, int index) const;

  std::string dir_;
  Options options_;
  SequenceInfo info_;
  Camera camera_;
  std::vector<FrameEntry> frames_;
  std::vector<PoseStamped> poses_;
  bool any_pose_ = false;
};

}  // namespace haustra::io
