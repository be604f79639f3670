#include "core/io/sequence_writer.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <system_error>
#include <utility>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/io/camera_yaml.h"
#include "core/io/files.h"
#include "core/io/folds_json.h"
#include "core/io/light_yaml.h"
#include "core/io/lumen_csv.h"
#include "core/io/tum.h"

namespace haustra::io {

using internal::EnsureDir;
using internal::Join;

absl::Status SequenceWriter::Options::Validate() const {
  if (frame_extension != ".png" && frame_extension != ".jpg") {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter: frame_extension must be \".png\" or \".jpg\", got \"",
                     frame_extension, "\""));
  }
  if (jpeg_quality < 0 || jpeg_quality > 100) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter: jpeg_quality must be in 0..100, got ", jpeg_quality));
  }
  return absl::OkStatus();
}

absl::StatusOr<SequenceWriter> SequenceWriter::Create(const std::string& dir, const Camera& camera,
                                                      const SequenceInfo& info,
                                                      const Options& options) {
  if (absl::Status st = options.Validate(); !st.ok()) return st;
  if (!(info.fps > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter for ", dir, ": fps must be > 0"));
  }
  if (camera.width_px() <= 0 || camera.height_px() <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter for ", dir, ": camera has no image size"));
  }
  const std::string frames_dir = Join(dir, "frames");
  if (internal::IsDir(frames_dir)) {
    std::error_code ec;
    if (!std::filesystem::is_empty(frames_dir, ec)) {
      return absl::AlreadyExistsError(
          absl::StrCat(frames_dir, " already holds files; write into an empty folder"));
    }
  }
  if (absl::Status st = EnsureDir(frames_dir); !st.ok()) return st;
  if (absl::Status st = WriteCameraYaml(Join(dir, "camera.yaml"), camera, "mask.png"); !st.ok()) {
    return st;
  }
  SequenceWriter w;
  w.dir_ = dir;
  w.options_ = options;
  w.info_ = info;
  w.camera_ = camera;
  return w;
}

absl::Status SequenceWriter::CheckFrame(const cv::Mat& image, double timestamp_s, bool has_pose,
                                        const cv::Mat& depth_mm) const {
  const int index = static_cast<int>(frames_.size());
  if (image.type() != CV_8UC1 && image.type() != CV_8UC3) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter frame ", index, ": image must be 8-bit gray or BGR"));
  }
  if (image.cols != camera_.width_px() || image.rows != camera_.height_px()) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter frame ", index, ": image is ", image.cols, " x ", image.rows,
                     " but the camera is ", camera_.width_px(), " x ", camera_.height_px()));
  }
  if (!std::isfinite(timestamp_s) ||
      (!frames_.empty() && !(timestamp_s > frames_.back().timestamp_s))) {
    return absl::InvalidArgumentError(absl::StrCat("SequenceWriter frame ", index, ": timestamp ",
                                                   timestamp_s, " must increase"));
  }
  if (index > 0 && has_pose != any_pose_) {
    return absl::InvalidArgumentError(absl::StrCat("SequenceWriter frame ", index,
                                                   ": give a GT pose for every frame or for none"));
  }
  if (!depth_mm.empty() &&
      (depth_mm.type() != CV_32FC1 || depth_mm.cols != image.cols || depth_mm.rows != image.rows)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SequenceWriter frame ", index, ": depth must be CV_32F mm of the image's size"));
  }
  return absl::OkStatus();
}

// gt/depth/NNNNNN.png: 16-bit, 1/100 mm, 0 = unknown.
absl::Status SequenceWriter::WriteDepth(const cv::Mat& depth_mm, int index) const {
  const std::string depth_dir = Join(dir_, "gt/depth");
  if (absl::Status st = EnsureDir(depth_dir); !st.ok()) return st;
  cv::Mat d16(depth_mm.size(), CV_16UC1);
  for (int v = 0; v < depth_mm.rows; ++v) {
    const float* src = depth_mm.ptr<float>(v);
    uint16_t* dst = d16.ptr<uint16_t>(v);
    for (int u = 0; u < depth_mm.cols; ++u) {
      const double cm100 = std::isfinite(src[u]) && src[u] > 0 ? std::round(src[u] * 100.0) : 0.0;
      dst[u] = static_cast<uint16_t>(std::min(cm100, 65535.0));
    }
  }
  return internal::WriteImage(Join(depth_dir, absl::StrFormat("%06d.png", index)), d16);
}

absl::Status SequenceWriter::AddFrame(const cv::Mat& image, double timestamp_s,
                                      const std::optional<Eigen::Isometry3d>& world_from_cam,
                                      const cv::Mat& depth_mm) {
  if (absl::Status st = CheckFrame(image, timestamp_s, world_from_cam.has_value(), depth_mm);
      !st.ok()) {
    return st;
  }
  const int index = static_cast<int>(frames_.size());
  FrameEntry entry;
  entry.index = index;
  entry.timestamp_s = timestamp_s;
  entry.file = absl::StrFormat("frames/%06d%s", index, options_.frame_extension);
  std::vector<int> params;
  if (options_.frame_extension == ".jpg") {
    params = {cv::IMWRITE_JPEG_QUALITY, options_.jpeg_quality};
  }
  if (absl::Status st = internal::WriteImage(Join(dir_, entry.file), image, params); !st.ok()) {
    return st;
  }
  if (!depth_mm.empty()) {
    if (absl::Status st = WriteDepth(depth_mm, index); !st.ok()) return st;
  }
  if (world_from_cam.has_value()) {
    any_pose_ = true;
    poses_.push_back(PoseStamped{timestamp_s, *world_from_cam});
  }
  frames_.push_back(std::move(entry));
  return absl::OkStatus();
}

absl::Status SequenceWriter::SetLight(const LightCalibration& light) {
  return WriteLightYaml(Join(dir_, "light.yaml"), light);
}

absl::Status SequenceWriter::SetGtFolds(const FoldSet& folds) {
  if (absl::Status st = EnsureDir(Join(dir_, "gt")); !st.ok()) return st;
  return WriteFoldsJson(Join(dir_, "gt/folds.json"), folds);
}

absl::Status SequenceWriter::SetGtLumen(const std::vector<LumenTruth>& rows) {
  if (absl::Status st = EnsureDir(Join(dir_, "gt")); !st.ok()) return st;
  return WriteLumenCsv(Join(dir_, "gt/lumen.csv"), rows);
}

absl::Status SequenceWriter::Finish() {
  if (frames_.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("SequenceWriter for ", dir_, ": no frames were added"));
  }
  std::string csv = "index,timestamp_s,file\n";
  for (const FrameEntry& f : frames_) {
    absl::StrAppend(&csv, f.index, ",", absl::StrFormat("%.9f", f.timestamp_s), ",", f.file, "\n");
  }
  if (absl::Status st = internal::WriteText(Join(dir_, "frames.csv"), csv); !st.ok()) return st;

  absl::Status st = internal::WriteYaml(Join(dir_, "sequence.yaml"), [&](cv::FileStorage& fs) {
    if (!info_.name.empty()) fs << "name" << info_.name;
    fs << "fps" << info_.fps;
    if (!info_.source.empty()) fs << "source" << info_.source;
    if (!info_.notes.empty()) fs << "notes" << info_.notes;
  });
  if (!st.ok()) return st;

  if (any_pose_) {
    if (absl::Status s = EnsureDir(Join(dir_, "gt")); !s.ok()) return s;
    return WriteTum(Join(dir_, "gt/poses.txt"), poses_,
                    {"timestamp tx ty tz qx qy qz qw  (world_from_cam, OpenCV camera axes, mm)"});
  }
  return absl::OkStatus();
}

}  // namespace haustra::io
