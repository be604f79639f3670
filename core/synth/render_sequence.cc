#include "core/synth/render_sequence.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/geometry.h"

namespace haustra::synth {

absl::StatusOr<Camera> DefaultCamera(int width_px, int height_px) {
  if (width_px < 16 || height_px < 16 || width_px > 8192 || height_px > 8192) {
    return absl::InvalidArgumentError(
        absl::StrCat("image size must be within 16 .. 8192 px, got ", width_px, " x ", height_px));
  }
  if (width_px == 320 && height_px == 320) {
    constexpr double kFovDeg = 156.0, kK1 = -0.02, kK2 = 0.003, kCircleRadiusPx = 158.0;
    const double theta = kFovDeg / 2.0 * M_PI / 180.0;
    const double t2 = theta * theta;
    const double theta_d = theta * (1.0 + kK1 * t2 + kK2 * t2 * t2);
    const double f_px = kCircleRadiusPx / theta_d;
    return Camera::Create(CameraModel::kKannalaBrandt, width_px, height_px, f_px, f_px,
                          (width_px - 1) / 2.0, (height_px - 1) / 2.0, {kK1, kK2, 0.0, 0.0},
                          kFovDeg);
  }
  return Camera::Equidistant(width_px, height_px, 140.0, std::min(width_px, height_px) / 2.0 - 2.0);
}

absl::Status SynthOptions::Validate() const {
  if (absl::Status s = phantom.Validate(); !s.ok()) return s;
  if (absl::Status s = trajectory.Validate(); !s.ok()) return s;
  if (!camera.has_value() &&
      (width_px < 16 || height_px < 16 || width_px > 8192 || height_px > 8192)) {
    return absl::InvalidArgumentError("width_px and height_px must be within 16 .. 8192");
  }
  if (ring_points < 8 || ring_points > 100000) {
    return absl::InvalidArgumentError("ring_points must be in [8, 100000]");
  }
  if (!(lumen_ahead_mm > 0.0)) return absl::InvalidArgumentError("lumen_ahead_mm must be > 0");
  return writer.Validate();
}

io::LumenTruth LumenTruthOf(const Centreline& centreline, double s_max_mm, const Camera& camera,
                            const Eigen::Isometry3d& world_from_cam, int index,
                            double lumen_ahead_mm) {
  const double s_cam_mm = centreline.ToTube(world_from_cam.translation()).s_mm;
  const double s_ahead_mm = std::min(s_cam_mm + lumen_ahead_mm, s_max_mm);
  const Eigen::Vector3d point_in_cam = world_from_cam.inverse() * centreline.PointAt(s_ahead_mm);
  io::LumenTruth truth;
  truth.index = index;
  truth.ahead_mm = s_ahead_mm - s_cam_mm;
  const std::optional<Eigen::Vector2d> pixel = camera.Project(point_in_cam);
  truth.centre_px = pixel ? *pixel : Eigen::Vector2d::Constant(std::nan(""));
  truth.in_view = pixel.has_value() && point_in_cam.z() > 0.0 &&
                  Camera::RayAngle(point_in_cam) < camera.fov_deg() / 2.0 * M_PI / 180.0;
  return truth;
}

namespace {

std::vector<io::LumenTruth> LumenTruthOfTrajectory(const SynthOptions& options,
                                                   const Phantom& phantom, const Camera& camera,
                                                   const Trajectory& traj) {
  std::vector<io::LumenTruth> rows;
  for (size_t i = 0; i < traj.world_from_cam.size(); ++i) {
    rows.push_back(LumenTruthOf(phantom.centreline(), options.phantom.tube.s_max_mm, camera,
                                traj.world_from_cam[i], static_cast<int>(i),
                                options.lumen_ahead_mm));
  }
  return rows;
}

absl::StatusOr<Camera> CameraOf(const SynthOptions& options) {
  if (options.camera.has_value()) return *options.camera;
  return DefaultCamera(options.width_px, options.height_px);
}

io::SequenceInfo SequenceInfoOf(const SynthOptions& options) {
  io::SequenceInfo info;
  info.name = options.name;
  info.fps = options.trajectory.fps;
  info.source = "haustra synth (phantom renderer)";
  const TrajectoryOptions& t = options.trajectory;
  info.notes = absl::StrFormat(
      "motion %s, %d frames, seed %d, tube radius %.1f mm, bend radius %.0f mm, %s; world = tube "
      "frame (origin on the centreline at s = 0, z along it)",
      t.motion, t.NumFrames(), static_cast<int64_t>(options.phantom.seed),
      options.phantom.tube.radius_mm, options.phantom.tube.bend_radius_mm,
      options.phantom.color ? "BGR" : "gray");
  return info;
}

// Folds whose ring centroid lies 10..150 mm ahead of the camera.
int FoldsInView(const io::FoldSet& folds, const Eigen::Isometry3d& world_from_cam) {
  const Eigen::Isometry3d cam_from_world = world_from_cam.inverse();
  int in_view = 0;
  for (const FoldRing& f : folds.folds) {
    const double z = (cam_from_world * ArcLengthCentroid(f.points_world_mm, true)).z();
    if (z >= 10.0 && z <= 150.0) ++in_view;
  }
  return in_view;
}

// Renders and adds every frame of the trajectory; *render_s = the time spent rendering.
absl::Status RenderFrames(const SynthOptions& options, const Phantom& phantom,
                          const CameraRays& rays, const Trajectory& traj,
                          io::SequenceWriter* writer, double* render_s) {
  for (size_t i = 0; i < traj.world_from_cam.size(); ++i) {
    const auto r0 = std::chrono::steady_clock::now();
    absl::StatusOr<RenderedFrame> frame =
        phantom.Render(rays, traj.world_from_cam[i], static_cast<uint64_t>(i));
    *render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - r0).count();
    if (!frame.ok()) {
      return absl::Status(frame.status().code(),
                          absl::StrCat("frame ", i, ": ", frame.status().message()));
    }
    if (absl::Status s =
            writer->AddFrame(frame->image, traj.timestamps_s[i], traj.world_from_cam[i],
                             options.write_depth ? frame->depth_mm : cv::Mat());
        !s.ok()) {
      return s;
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<SynthSummary> RenderSequence(const SynthOptions& options, const std::string& dir) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  const auto start = std::chrono::steady_clock::now();
  absl::StatusOr<Camera> camera = CameraOf(options);
  if (!camera.ok()) return camera.status();
  absl::StatusOr<Phantom> phantom = Phantom::Create(options.phantom);
  if (!phantom.ok()) return phantom.status();
  absl::StatusOr<Trajectory> traj = MakeTrajectory(options.trajectory, phantom->centreline());
  if (!traj.ok()) return traj.status();
  absl::StatusOr<CameraRays> rays = CameraRays::Create(*camera);
  if (!rays.ok()) return rays.status();

  absl::StatusOr<io::SequenceWriter> writer =
      io::SequenceWriter::Create(dir, *camera, SequenceInfoOf(options), options.writer);
  if (!writer.ok()) return writer.status();
  if (absl::Status s = writer->SetLight(phantom->Light()); !s.ok()) return s;
  const io::FoldSet folds = phantom->FoldRings(options.ring_points);
  if (absl::Status s = writer->SetGtFolds(folds); !s.ok()) return s;
  const std::vector<io::LumenTruth> lumen =
      LumenTruthOfTrajectory(options, *phantom, *camera, *traj);
  if (absl::Status s = writer->SetGtLumen(lumen); !s.ok()) return s;

  SynthSummary summary;
  summary.width_px = camera->width_px();
  summary.height_px = camera->height_px();
  summary.folds = static_cast<int>(folds.folds.size());
  summary.folds_in_view = FoldsInView(folds, traj->world_from_cam.front());
  double render_s = 0.0;
  if (absl::Status s = RenderFrames(options, *phantom, *rays, *traj, &*writer, &render_s);
      !s.ok()) {
    return s;
  }
  summary.frames = static_cast<int>(traj->world_from_cam.size());
  if (absl::Status s = writer->Finish(); !s.ok()) return s;
  summary.render_ms_per_frame = 1000.0 * render_s / std::max(1, summary.frames);
  summary.total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace haustra::synth
