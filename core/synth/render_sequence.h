// Rendering a whole phantom sequence into a sequence folder (../shared/docs/sequence-format.md)
// with its ground truth: gt/poses.txt (world_from_cam, world = the tube frame of phantom.h),
// gt/depth/ (ray distance), gt/folds.json (ridge rings), gt/lumen.csv (where the lumen lies,
// core/io/lumen_csv.h) and light.yaml. The folder is written by
// io::SequenceWriter, the one writer of sequences.
#pragma once

#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/io/sequence_writer.h"
#include "core/synth/phantom.h"
#include "core/synth/trajectory.h"

namespace haustra::synth {

// The default capsule camera for an image size. 320 x 320: the PillCam SB3 of Koulaouzidis et
// al., Kannala-Brandt with 156 deg field of view, a mild barrel term (k1 = -0.02, k2 = 0.003)
// and an image circle of radius 158 px. Any other size: Xu et al.'s equidistant camera (D = 0),
// 140 deg, image circle of radius min(width, height) / 2 - 2 px centred in the image (960 x 720
// is their resolution; the corners beyond the circle are outside the lens).
absl::StatusOr<Camera> DefaultCamera(int width_px, int height_px);

struct SynthOptions {
  PhantomOptions phantom;
  TrajectoryOptions trajectory;
  int width_px = 320;
  int height_px = 320;
  std::optional<Camera> camera;        // overrides DefaultCamera(width_px, height_px)
  io::SequenceWriter::Options writer;  // ".png" (default) or ".jpg" with its quality
  bool write_depth = true;             // gt/depth/*.png
  int ring_points = 360;               // points per ridge ring in gt/folds.json
  // gt/lumen.csv: the lumen's centre is where the centreline point this far (mm, along the
  // tube) ahead of the camera projects, as ../shared/tools/blender/lumen_truth.py defines it.
  double lumen_ahead_mm = 150.0;
  std::string name = "phantom";
  absl::Status Validate() const;
};

struct SynthSummary {
  int frames = 0;
  int width_px = 0, height_px = 0;
  int folds = 0;
  int folds_in_view = 0;             // folds whose ring centroid lies 10..150 mm ahead of frame 0
  double render_ms_per_frame = 0.0;  // rendering alone
  double total_s = 0.0;              // with encoding and writing
};

// One frame's lumen truth (gt/lumen.csv): the centreline point lumen_ahead_mm further along the
// tube than the camera (from the arc length s of the camera centre, clipped to the tube's end
// s_max_mm; ahead_mm = how far that is) projected through the camera. in_view when the point is
// in front of the camera (z > 0) and inside its field of view; centre_px is NaN when the camera
// model cannot project it.
io::LumenTruth LumenTruthOf(const Centreline& centreline, double s_max_mm, const Camera& camera,
                            const Eigen::Isometry3d& world_from_cam, int index,
                            double lumen_ahead_mm = 150.0);

// Renders every frame of the trajectory and writes the folder with io::SequenceWriter (which
// refuses a folder that holds a sequence already). Deterministic for given options.
absl::StatusOr<SynthSummary> RenderSequence(const SynthOptions& options, const std::string& dir);

}  // namespace haustra::synth
