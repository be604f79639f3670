// haustra synth: renders a phantom sequence with ground truth into a sequence folder.
#include <algorithm>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "client/commands.h"
#include "core/synth/render_sequence.h"

namespace haustra::cli {
namespace {

struct SynthArgs {
  std::string out;
  std::string motion = "1";
  int width_px = 320;
  int height_px = 320;
  int frames = 0;
  uint64_t seed = 1;
  double noise_sigma = synth::NoiseOptions().read_sigma_gray;
  int jpeg_quality = -1;  // < 0: PNG
  std::vector<double> rotation_deg;
  std::vector<double> translation_mm;
  std::vector<double> start_offset_mm;
  double distance_mm = synth::TrajectoryOptions().long_distance_mm;
  double fps = 5.0;
  double radius_mm = synth::TubeOptions().radius_mm;
  double bend_radius_mm = synth::TubeOptions().bend_radius_mm;
  bool gray = false;
  bool clean = false;
  bool no_depth = false;
  bool parallel = false;
};

int RunSynth(const SynthArgs& args, bool motion_given) {
  synth::SynthOptions o;
  o.phantom = args.clean ? synth::CleanPhantomOptions() : synth::PhantomOptions();
  o.phantom.seed = args.seed;
  o.phantom.color = !args.gray;
  o.phantom.parallel = args.parallel;
  if (!args.clean) o.phantom.noise.read_sigma_gray = args.noise_sigma;
  o.phantom.tube.radius_mm = args.radius_mm;
  o.phantom.tube.bend_radius_mm = args.bend_radius_mm;
  o.trajectory.motion = args.motion;
  o.trajectory.num_frames = args.frames;
  o.trajectory.fps = args.fps;
  o.trajectory.seed = args.seed;
  o.trajectory.long_distance_mm = args.distance_mm;
  o.phantom.tube.s_max_mm = std::max(o.phantom.tube.s_max_mm, args.distance_mm + 250.0);
  const bool custom = !args.rotation_deg.empty() || !args.translation_mm.empty();
  if (custom) {
    if (motion_given && args.motion != "custom") {
      std::fprintf(stderr, "haustra synth: --rotation-deg / --translation-mm need --motion custom\n");
      return 2;
    }
    o.trajectory.motion = "custom";
    if (!args.rotation_deg.empty()) {
      o.trajectory.rotation_deg = {args.rotation_deg[0], args.rotation_deg[1], args.rotation_deg[2]};
    }
    if (!args.translation_mm.empty()) {
      o.trajectory.translation_mm = {args.translation_mm[0], args.translation_mm[1],
                                     args.translation_mm[2]};
    }
  }
  if (!args.start_offset_mm.empty()) {
    o.trajectory.start_offset_mm = {args.start_offset_mm[0], args.start_offset_mm[1]};
  }
  o.width_px = args.width_px;
  o.height_px = args.height_px;
  if (args.jpeg_quality >= 0) {
    o.writer.frame_extension = ".jpg";
    o.writer.jpeg_quality = args.jpeg_quality;
  }
  o.write_depth = !args.no_depth;
  o.name = "phantom-motion-" + o.trajectory.motion;

  const absl::StatusOr<synth::SynthSummary> summary = synth::RenderSequence(o, args.out);
  if (!summary.ok()) {
    std::fprintf(stderr, "haustra synth: %s\n", std::string(summary.status().message()).c_str());
    return 1;
  }
  std::printf(
      "wrote %s: %d frames %d x %d (%s, %s), motion %s, %d folds (%d within 10-150 mm of frame "
      "0), gt poses%s, folds.json, light.yaml\n"
      "render %.1f ms/frame, %.2f s in all\n",
      args.out.c_str(), summary->frames, summary->width_px, summary->height_px,
      args.gray ? "gray" : "BGR", args.jpeg_quality >= 0 ? "jpg" : "png",
      o.trajectory.motion.c_str(), summary->folds, summary->folds_in_view,
      o.write_depth ? ", depth" : "", summary->render_ms_per_frame, summary->total_s);
  return 0;
}

}  // namespace

void AddSynthCommand(CLI::App& app) {
  auto args = std::make_shared<SynthArgs>();
  CLI::App* cmd = app.add_subcommand(
      "synth", "Render a phantom colon sequence with ground truth (poses, depth, fold rings)");
  cmd->add_option("--out", args->out, "Output sequence folder")->required();
  CLI::Option* motion =
      cmd->add_option("--motion", args->motion,
                      "1..4 = Xu et al. Table II (1: 5 mm + 2 deg yaw, 2: 10 mm + 2 deg pitch, "
                      "3: 5 mm + 2 yaw + 1 pitch, 4: 10 mm + 1 yaw + 2 pitch), long = forward "
                      "and back along the colon, custom = --rotation-deg/--translation-mm")
          ->check(CLI::IsMember({"1", "2", "3", "4", "long", "custom"}))
          ->capture_default_str();
  cmd->add_option("--width", args->width_px, "Image width, px (320 x 320 = PillCam SB3)")
      ->capture_default_str();
  cmd->add_option("--height", args->height_px, "Image height, px")->capture_default_str();
  cmd->add_option("--frames", args->frames, "Number of frames (default 50, 200 for long)");
  cmd->add_option("--seed", args->seed, "Seed of the folds, texture, noise and tremor")
      ->capture_default_str();
  cmd->add_option("--noise", args->noise_sigma, "Gaussian read noise, gray levels")
      ->capture_default_str();
  cmd->add_option("--jpeg", args->jpeg_quality, "Write JPEG frames of this quality (0-100)")
      ->check(CLI::Range(0, 100));
  cmd->add_option("--rotation-deg", args->rotation_deg,
                  "custom: total rotation vector rx,ry,rz (deg, first camera's axes)")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--translation-mm", args->translation_mm,
                  "custom: total translation tx,ty,tz (mm, first camera's axes)")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--start-offset-mm", args->start_offset_mm, "Start offset from the axis x,y (mm)")
      ->delimiter(',')
      ->expected(2);
  cmd->add_option("--distance-mm", args->distance_mm, "long: distance forward before coming back")
      ->capture_default_str();
  cmd->add_option("--fps", args->fps, "Frame rate for the timestamps")->capture_default_str();
  cmd->add_option("--radius-mm", args->radius_mm, "Tube radius")->capture_default_str();
  cmd->add_option("--bend-radius-mm", args->bend_radius_mm, "Centreline bend radius (0 = straight)")
      ->capture_default_str();
  cmd->add_flag("--gray", args->gray, "Gray frames instead of BGR");
  cmd->add_flag("--clean", args->clean, "No noise, texture or specular (photometric checks)");
  cmd->add_flag("--no-depth", args->no_depth, "Do not write gt/depth");
  cmd->add_flag("--parallel", args->parallel, "Render with all cores (same bytes)");
  cmd->callback([args, motion]() {
    const int code = RunSynth(*args, motion->count() > 0);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace haustra::cli
