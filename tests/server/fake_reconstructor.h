// A deterministic stand-in for the real pipelines: every result depends on the frame's pixels
// and on every earlier frame of the session (a running hash), so frames processed out of
// order, twice, or by the wrong session give different results. White frames are rejected
// (an error Status), as the core rejects input it cannot take.
#pragma once

#include <cmath>
#include <cstdint>
#include <memory>
#include <string_view>

#include <opencv2/core.hpp>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/pipeline/reconstructor.h"

namespace haustra::testing {

class FakeReconstructor final : public Reconstructor {
 public:
  FakeReconstructor(const Camera& camera, const LightCalibration& light, uint64_t seed)
      : width_px_(camera.width_px()), height_px_(camera.height_px()), metric_(light.known),
        state_(seed) {}

  absl::StatusOr<FrameResult> ProcessFrame(const FrameInput& frame) override {
    if (frame.image.cols != width_px_ || frame.image.rows != height_px_) {
      return absl::InvalidArgumentError("wrong image size");
    }
    const double mean = cv::mean(frame.image)[0];
    if (mean > 250.0) return absl::InvalidArgumentError("fake pipeline rejects white frames");
    state_ = state_ * 6364136223846793005ULL + static_cast<uint64_t>(std::llround(mean * 1000)) +
             static_cast<uint64_t>(frame.index);
    const double s = static_cast<double>(state_ % 1000) / 10.0;  // 0..100
    FrameResult r;
    r.index = frame.index;
    r.timestamp_s = frame.timestamp_s;
    r.status = frames_ == 0 ? FrameStatus::kReference : FrameStatus::kOk;
    r.message = absl::StrCat("fake frame ", frame.index);
    r.lumen.found = true;
    r.lumen.centre_px = {mean / 10.0, s};
    r.lumen.area_px = 100.0 + s;
    r.lumen.mean_gray = mean;
    r.lumen.confidence = 0.5 + s / 1000.0;
    r.lumen.outline_px = {{1, 2}, {3, 4}, {5, s}};
    for (int c = 0; c < 2; ++c) {
      FoldContour contour;
      contour.label = static_cast<int>((frame.index + c) % 3);
      contour.closed = c == 0;
      for (int i = 0; i < 40; ++i) {
        const double a = i * 0.157;
        contour.points_px.push_back({16 + 8 * std::cos(a), 16 + 8 * std::sin(a) + c});
        contour.points_ref_mm.push_back({std::cos(a) * s, std::sin(a), 10.0 + c});
        contour.points_world_mm.push_back({std::cos(a), std::sin(a) * s, 20.0 + frame.index});
        contour.points_cam_mm.push_back({std::cos(a), std::sin(a), 5.0 + s});
      }
      r.contours.push_back(std::move(contour));
    }
    r.has_pose = true;
    r.reference_index = 0;
    r.ref_from_frame = MakeIsometry({0.0, 0.01 * s, 0.0}, {0.0, 0.0, s});
    world_from_frame_ = world_from_frame_ * MakeIsometry({0.001 * s, 0.0, 0.0}, {0.0, 0.0, 1.0});
    r.world_from_frame = world_from_frame_;
    r.omega_residual_mm = s / 100.0;
    r.omega_inliers = static_cast<int>(state_ % 50);
    r.pose_confidence = s / 100.0;
    r.pose_rotation_sigma_deg = s / 300.0;
    r.pose_direction_sigma_deg = s / 30.0;
    r.travel_distance_mm = 2.0 * frames_ + s / 100.0;
    r.distance_from_start_mm = 1.0 * frames_ + s / 100.0;
    r.best_omega_index = frames_ == 0 ? -1 : frame.index - 1;
    r.best_ref_from_frame = r.ref_from_frame;
    r.best_omega_residual_mm = s / 200.0;
    r.metric_scale = metric_;
    r.timings = {{"fake", 0.5}};
    ++frames_;

    RegisteredFold fold;
    fold.label = static_cast<int>(frames_);
    fold.points_world_mm = r.contours[0].points_world_mm;
    fold.circumference_mm = s;
    fold.closed = true;
    fold.first_frame = frame.index;
    fold.last_frame = frame.index;
    fold.observations = 1;
    model_.folds.push_back(std::move(fold));
    model_.trajectory.push_back({frame.index, frame.timestamp_s, world_from_frame_});
    model_.metric_scale = metric_;
    model_.travel_distance_mm = r.travel_distance_mm;
    model_.distance_from_start_mm = r.distance_from_start_mm;
    return r;
  }

  ReconstructionModel Model() const override { return model_; }
  std::string_view pipeline_name() const override { return "fake"; }

 private:
  int width_px_, height_px_;
  bool metric_;
  uint64_t state_;
  int64_t frames_ = 0;
  Eigen::Isometry3d world_from_frame_ = Eigen::Isometry3d::Identity();
  ReconstructionModel model_;
};

inline absl::StatusOr<std::unique_ptr<Reconstructor>> MakeFakeReconstructor(
    std::string_view pipeline, const Camera& camera, const LightCalibration& light,
    const PipelineOptions& options) {
  if (pipeline != "fake" && pipeline != "fake2") {
    return absl::InvalidArgumentError(absl::StrCat("no pipeline ", std::string(pipeline)));
  }
  return std::make_unique<FakeReconstructor>(camera, light, options.seed);
}

}  // namespace haustra::testing
