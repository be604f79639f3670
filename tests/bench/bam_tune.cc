// Development loop for the pipelines' accuracy: renders (once, cached) the phantom sequences of
// Xu et al.'s four motions, runs a pipeline and scores its model in memory with core/eval
// (../shared/docs/evaluation.md): visible GT folds, those matched, frames with a pose, fold
// depth and circumference error (%, after the 0# scale), ref_from_last translation and
// rotation error (%; n/a below evaluation.md's thresholds).
//   bam_tune CACHE_DIR [motions=1234] [sizes=320,960] [sequences=DIR,DIR...] [pipelines=bam,single-frame]
//            [depth=near_light,paper] [frames=0] [verbose=0] [seed=1]
//            [flow_side=PX] [refine_side=PX] [fixed_point=N] [sor=N] [dis_iterations=N]
//            [dis_stride=PX] [finest=N] [alpha=F]  (FlowOptions)
//            [smooth=N] [gridang=DEG] [grid=F] [epiinl=RAD] [epipar=RAD] [pexp=F] [common=F] ... (BamOptions)
// Every option key defaults to the pipeline's default, so no keys = what `haustra eval` runs.
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "client/results_writer.h"
#include "core/common/heap.h"
#include "core/eval/metrics.h"
#include "core/io/sequence_reader.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/pipelines.h"
#include "core/synth/render_sequence.h"
#include "tests/bench/args.h"

namespace {

using haustra::bench::Arg;

// A percentage, or n/a.
std::string Pct(const std::optional<double>& v) {
  return v ? absl::StrFormat("%8.1f", *v) : std::string("     n/a");
}

// The model's scores as table columns (after name, pipeline and depth model); *detail gets the
// scored folds' depths and circumferences (GT / scaled estimate, mm) and the motion.
std::string ScoreColumns(const haustra::ReconstructionModel& model,
                         const haustra::eval::GroundTruth& truth, std::string* detail) {
  using namespace haustra;
  const eval::Reconstruction rec{client::TrajectoryOf(model), client::FoldSetOf(model),
                                 model.metric_scale, {}, {}};
  const absl::StatusOr<eval::EvalReport> report = eval::Evaluate(truth, rec);
  if (!report.ok()) {
    return absl::StrFormat("%5s %5s %5d  not scored: %s", "-", "-", 0, report.status().message());
  }
  const eval::FoldMetrics& f = report->folds;
  const eval::MotionMetrics& m = report->motion;
  std::string out = absl::StrFormat(
      "%5d %5d %5d %s %s %s %s", f.visible, f.matched_visible,
      report->trajectory.frames_reconstructed,
      Pct(f.scored_depth > 0 ? std::optional<double>(f.depth_error_pct_mean) : std::nullopt),
      Pct(f.scored_circumference > 0 ? std::optional<double>(f.circumference_error_pct_mean)
                                     : std::nullopt),
      Pct(m.translation_error_pct), Pct(m.rotation_error_pct));
  for (const eval::FoldRow& row : f.rows) {
    if (!row.scored) continue;
    absl::StrAppend(detail, absl::StrFormat(" d%.0f/%.0f", row.depth_gt_mm, row.depth_rec_mm));
    if (row.circumference_scored) {
      absl::StrAppend(detail, absl::StrFormat(" c%.0f/%.0f", row.circumference_gt_mm,
                                               row.circumference_rec_mm));
    }
  }
  if (m.available) {
    absl::StrAppend(detail, absl::StrFormat(
        " t_gt=(%.2f %.2f %.2f) t=(%.2f %.2f %.2f) r_gt=(%.2f %.2f %.2f) r=(%.2f %.2f %.2f)",
        m.t_gt_mm.x(), m.t_gt_mm.y(), m.t_gt_mm.z(), m.t_est_mm.x(), m.t_est_mm.y(),
        m.t_est_mm.z(), m.r_gt_deg.x(), m.r_gt_deg.y(), m.r_gt_deg.z(), m.r_est_deg.x(),
        m.r_est_deg.y(), m.r_est_deg.z()));
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace haustra;
  if (argc < 2) { std::fprintf(stderr, "usage: bam_tune CACHE_DIR [key=value...]\n"); return 2; }
  const std::string cache = argv[1];
  cv::setNumThreads(std::stoi(Arg(argc, argv, "threads", "1")));
  RetainFreedHeap(kDefaultMallocRetainMib);  // as the server and `haustra eval` run
  const std::string motions = Arg(argc, argv, "motions", "1234");
  const std::vector<std::string> sizes = absl::StrSplit(Arg(argc, argv, "sizes", "320,960"), ',');
  const std::vector<std::string> pipelines = absl::StrSplit(Arg(argc, argv, "pipelines", "bam,single-frame"), ',');
  const std::vector<std::string> depths = absl::StrSplit(Arg(argc, argv, "depth", "near_light,paper"), ',');
  const int frames = std::stoi(Arg(argc, argv, "frames", "0"));
  const bool verbose = Arg(argc, argv, "verbose", "0") == "1";
  const bool use_light = Arg(argc, argv, "light", "0") == "1";
  // Another phantom (folds, texture, noise: PhantomOptions::seed); its sequences are cached as
  // <name>_s<seed>. 1 = the suite's phantom.
  const uint64_t seed = std::stoull(Arg(argc, argv, "seed", "1"));
  std::printf("%-14s %-12s %-10s %5s %5s %5s %8s %8s %8s %8s %6s\n", "sequence", "pipeline", "depth", "vis",
              "match", "poses", "depth%", "circ%", "trans%", "rot%", "ms/f");
  // The sequences to score: the listed folders (any sequence with gt/, e.g. ../shared/data's),
  // or the phantom's motions, rendered into the cache when missing.
  std::vector<std::pair<std::string, std::string>> named_dirs;  // (name, folder)
  const std::string listed = Arg(argc, argv, "sequences", "");
  for (const std::string& dir : std::vector<std::string>(absl::StrSplit(listed, ',', absl::SkipEmpty()))) {
    const std::filesystem::path path = std::filesystem::path(dir).lexically_normal();
    named_dirs.emplace_back((path.has_filename() ? path : path.parent_path()).filename().string(), dir);
  }
  for (const std::string& size : listed.empty() ? sizes : std::vector<std::string>{}) {
    const int w = size == "960" ? 960 : 320, h = size == "960" ? 720 : 320;
    for (char m : motions) {
      const std::string name = absl::StrCat("m", std::string(1, m), "_", w, "x", h, seed == 1 ? "" : absl::StrCat("_s", seed));
      const std::string dir = cache + "/" + name;
      named_dirs.emplace_back(name, dir);
      if (!std::filesystem::exists(dir + "/sequence.yaml")) {
        synth::SynthOptions so;
        so.trajectory.motion = std::string(1, m);
        so.trajectory.num_frames = frames;
        so.width_px = w;
        so.height_px = h;
        so.writer.frame_extension = ".jpg";
        so.writer.jpeg_quality = 85;
        so.write_depth = false;
        so.phantom.parallel = true;
        so.phantom.seed = seed;
        so.name = name;
        auto sum = synth::RenderSequence(so, dir);
        if (!sum.ok()) { std::fprintf(stderr, "%s: %s\n", name.c_str(), std::string(sum.status().message()).c_str()); return 1; }
        std::fprintf(stderr, "rendered %s: %d frames, %.0f ms/frame\n", name.c_str(), sum->frames, sum->render_ms_per_frame);
      }
    }
  }
  if (pipelines.size() == 1 && pipelines[0] == "none") return 0;  // render only
  for (const auto& [name, dir] : named_dirs) {
    auto seq = io::ReadSequence(dir);
    if (!seq.ok()) { std::fprintf(stderr, "%s\n", std::string(seq.status().message()).c_str()); return 1; }
    std::vector<Eigen::Isometry3d> gt;
    for (const auto& p : *seq->gt_poses) gt.push_back(p.world_from_cam);
    const eval::GroundTruth truth = eval::GroundTruthOf(*seq);
    std::vector<cv::Mat> images;
    for (size_t i = 0; i < seq->frames.size(); ++i) images.push_back(*io::ReadFrame(*seq, static_cast<int>(i)));
    for (const std::string& pipe : pipelines) {
      for (const std::string& dm : depths) {
        PipelineOptions po;
        po.depth_model = dm;
        LightCalibration light = use_light && seq->light ? *seq->light : LightCalibration{};
        auto rec = MakeReconstructor(pipe, seq->camera, light, po);
        if (pipe == "bam") {
          BamOptions bo = *BamOptionsFrom(po);
          // Every key defaults to the pipeline's own default (BamOptions), so that a run with
          // no keys scores the configuration that `haustra eval` runs.
          bo.epipolar.refine_iterations = std::stoi(Arg(argc, argv, "epiref", std::to_string(bo.epipolar.refine_iterations)));
          bo.epipolar_grid_max_off_axis_deg = std::stod(Arg(argc, argv, "gridang", std::to_string(bo.epipolar_grid_max_off_axis_deg)));
          bo.epipolar_grid_fraction = std::stod(Arg(argc, argv, "grid", std::to_string(bo.epipolar_grid_fraction)));
          bo.epipolar.ransac_threshold = std::stod(Arg(argc, argv, "epithr", std::to_string(bo.epipolar.ransac_threshold)));
          bo.epipolar.refine_inlier_rad = std::stod(Arg(argc, argv, "epiinl", std::to_string(bo.epipolar.refine_inlier_rad)));
          bo.pose_smoothing_frames = std::stoi(Arg(argc, argv, "smooth", std::to_string(bo.pose_smoothing_frames)));
          FlowOptions& fo = bo.flow;
          fo.max_side_px = std::stoi(Arg(argc, argv, "flow_side", std::to_string(fo.max_side_px)));
          fo.refinement_max_side_px =
              std::stoi(Arg(argc, argv, "refine_side", std::to_string(fo.refinement_max_side_px)));
          fo.refinement_fixed_point_iterations = std::stoi(
              Arg(argc, argv, "fixed_point", std::to_string(fo.refinement_fixed_point_iterations)));
          fo.refinement_sor_iterations =
              std::stoi(Arg(argc, argv, "sor", std::to_string(fo.refinement_sor_iterations)));
          fo.gradient_descent_iterations = std::stoi(
              Arg(argc, argv, "dis_iterations", std::to_string(fo.gradient_descent_iterations)));
          fo.patch_stride_px =
              std::stoi(Arg(argc, argv, "dis_stride", std::to_string(fo.patch_stride_px)));
          auto num = [&](const char* key, double def) { return std::stod(Arg(argc, argv, key, std::to_string(def))); };
          fo.dis_finest_scale = static_cast<int>(num("finest", fo.dis_finest_scale));
          fo.refinement_alpha = static_cast<float>(num("alpha", fo.refinement_alpha));
          bo.min_common_label_fraction = num("common", bo.min_common_label_fraction);
          bo.epipolar.min_median_parallax_rad = num("epipar", bo.epipolar.min_median_parallax_rad);
          bo.correspondence_stride = static_cast<int>(num("qstride", bo.correspondence_stride));
          bo.fusion.smoothing_half_bins = static_cast<int>(num("fsmooth", bo.fusion.smoothing_half_bins));
          bo.fusion.azimuth_bins = static_cast<int>(num("fbins", bo.fusion.azimuth_bins));
          bo.fusion.planar_rings = num("planar", bo.fusion.planar_rings) != 0;
          bo.scale_parallax_exponent = num("pexp", bo.scale_parallax_exponent);
          bo.epipolar_contour_stride = static_cast<int>(num("cstride", bo.epipolar_contour_stride));
          bo.epipolar.refine_iterations = static_cast<int>(num("epiit", bo.epipolar.refine_iterations));
          bo.epipolar.start_inlier_factor = num("epiwide", bo.epipolar.start_inlier_factor);
          bo.epipolar.refine_inlier_rad = num("epirin", bo.epipolar.refine_inlier_rad);
          rec = MakeBamReconstructor(seq->camera, light, bo);
        }
        if (!rec.ok()) { std::fprintf(stderr, "%s\n", std::string(rec.status().message()).c_str()); return 1; }
        double total_ms = 0;
        std::map<std::string, double> stage_ms;
        for (size_t i = 0; i < images.size(); ++i) {
          auto r = (*rec)->ProcessFrame({images[i], static_cast<int64_t>(i), seq->frames[i].timestamp_s});
          if (!r.ok()) { std::fprintf(stderr, "frame %zu: %s\n", i, std::string(r.status().message()).c_str()); return 1; }
          for (const auto& t : r->timings) {
            stage_ms[t.stage] += t.ms;
            if (t.stage == "total") total_ms += t.ms;
          }
          if (i == 0 && Arg(argc, argv, "dump", "") != "") {
            cv::Mat vis = images[0].clone();
            if (vis.channels() == 1) cv::cvtColor(vis, vis, cv::COLOR_GRAY2BGR);
            const Eigen::Isometry3d cam_from_world = gt[0].inverse();
            for (const FoldRing& ring : seq->gt_folds->folds) {
              for (const auto& p : ring.points_world_mm) {
                const auto px = seq->camera.Project(cam_from_world * p);
                if (px && seq->camera.IsValidPixel(*px)) cv::circle(vis, cv::Point(std::lround(px->x()), std::lround(px->y())), 0, cv::Scalar(0, 255, 0), -1);
              }
            }
            for (const auto& c : r->contours)
              for (const auto& p : c.points_px) cv::circle(vis, cv::Point(std::lround(p.x()), std::lround(p.y())), 0, cv::Scalar(0, 0, 255), -1);
            const cv::Rect crop(vis.cols / 4, vis.rows / 4, vis.cols / 2, vis.rows / 2);
            cv::Mat big;
            cv::resize(vis(crop), big, {}, 3, 3, cv::INTER_NEAREST);
            cv::imwrite(Arg(argc, argv, "dump", ""), big);
          }
          if (verbose) {
            std::string labels;
            for (const auto& c : r->contours) labels += absl::StrCat(" ", c.label, c.closed ? "c" : "p", "(", c.points_px.size(), ")");
            const Eigen::Isometry3d g = gt[0].inverse() * gt[i];
            const Eigen::Vector3d rv = RotationVector(r->world_from_frame.linear()) * 57.2958, gv = RotationVector(g.linear()) * 57.2958;
            std::printf("  f%zu %s%s inl=%d res=%.3f t=(%.2f %.2f %.2f) gt=(%.2f %.2f %.2f) r=(%.2f %.2f %.2f) gt=(%.2f %.2f %.2f) %s\n", i, std::string(FrameStatusName(r->status)).c_str(), labels.c_str(),
                        r->omega_inliers, r->omega_residual_mm, r->world_from_frame.translation().x(),
                        r->world_from_frame.translation().y(), r->world_from_frame.translation().z(),
                        g.translation().x(), g.translation().y(), g.translation().z(), rv.x(), rv.y(), rv.z(), gv.x(), gv.y(), gv.z(), r->message.c_str());
          }
        }
        const ReconstructionModel model = (*rec)->Model();
        std::string detail;
        const std::string scores = ScoreColumns(model, truth, &detail);
        std::printf("%-14s %-12s %-10s %s %6.1f %s\n", name.c_str(), pipe.c_str(), dm.c_str(),
                    scores.c_str(), total_ms / images.size(), verbose ? detail.c_str() : "");
        if (verbose) {
          for (const auto& [k, v] : stage_ms) std::printf("   %s %.2f ms/frame\n", k.c_str(), v / images.size());
        }
        std::fflush(stdout);
      }
    }
  }
  return 0;
}
