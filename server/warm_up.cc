#include "server/warm_up.h"

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"
#include "core/synth/phantom.h"
#include "core/synth/render_sequence.h"
#include "core/synth/trajectory.h"
#include "server/session.h"

namespace haustra::server {

absl::StatusOr<WarmUpReport> WarmUp(const ReconstructorFactory& factory, const std::string& pipeline,
                                    int threads, int frames) {
  if (threads < 1) return absl::InvalidArgumentError("warm-up needs at least 1 thread");
  if (frames < 2) return absl::InvalidArgumentError("warm-up needs at least 2 frames");
  const auto start = std::chrono::steady_clock::now();
  absl::StatusOr<Camera> camera = synth::DefaultCamera(320, 320);
  if (!camera.ok()) return camera.status();
  absl::StatusOr<synth::Phantom> phantom = synth::Phantom::Create(synth::PhantomOptions{});
  if (!phantom.ok()) return phantom.status();
  synth::TrajectoryOptions trajectory_options;
  trajectory_options.num_frames = frames;
  absl::StatusOr<synth::Trajectory> trajectory =
      synth::MakeTrajectory(trajectory_options, phantom->centreline());
  if (!trajectory.ok()) return trajectory.status();
  absl::StatusOr<synth::CameraRays> rays = synth::CameraRays::Create(*camera);
  if (!rays.ok()) return rays.status();
  // Encoded as clients send frames (PNG and JPEG in turn), decoded by the server's DecodeFrame.
  std::vector<std::string> encoded;
  for (int i = 0; i < frames; ++i) {
    absl::StatusOr<synth::RenderedFrame> frame =
        phantom->Render(*rays, trajectory->world_from_cam[i], static_cast<uint64_t>(i) + 1);
    if (!frame.ok()) return frame.status();
    std::vector<uint8_t> bytes;
    if (!cv::imencode(i % 2 == 0 ? ".png" : ".jpg", frame->image, bytes))
      return absl::InternalError("warm-up: cannot encode a phantom frame");
    encoded.emplace_back(bytes.begin(), bytes.end());
  }
  const LightCalibration light = phantom->Light();

  std::mutex mu;
  absl::Status failure;
  std::atomic<int> posed{0};
  std::vector<std::thread> workers;
  for (int t = 0; t < threads; ++t) {
    workers.emplace_back([&] {
      absl::StatusOr<std::unique_ptr<Reconstructor>> reconstructor =
          factory(pipeline, *camera, light, PipelineOptions{});
      absl::Status status = reconstructor.status();
      for (int i = 0; status.ok() && i < frames; ++i) {
        absl::StatusOr<cv::Mat> image = DecodeFrame(encoded[i], camera->width_px(), camera->height_px());
        if (!image.ok()) {
          status = image.status();
          break;
        }
        absl::StatusOr<FrameResult> result = (*reconstructor)->ProcessFrame(
            FrameInput{*image, i, trajectory->timestamps_s[i]});
        if (!result.ok()) {
          status = absl::Status(result.status().code(),
                                absl::StrCat("warm-up frame ", i, ": ", result.status().message()));
        } else if (result->has_pose) {
          ++posed;
        }
      }
      if (!status.ok()) {
        std::lock_guard<std::mutex> lock(mu);
        if (failure.ok()) failure = status;
      }
    });
  }
  for (std::thread& worker : workers) worker.join();
  if (!failure.ok()) return failure;
  WarmUpReport report;
  report.frames = threads * frames;
  report.posed = posed.load();
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

}  // namespace haustra::server
