// The pipelines' test fixtures on the phantom (core/synth): a rendered trajectory, and a short
// version of the evaluation suite (tests/eval_suite.sh) scored by core/eval.
#pragma once

#include <cstdio>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "absl/status/statusor.h"
#include "core/eval/metrics.h"
#include "core/io/sequence.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/pipelines.h"
#include "core/synth/phantom.h"
#include "core/synth/render_sequence.h"
#include "core/synth/trajectory.h"

namespace haustra::pipeline_test {

inline Camera PhantomCamera() { return *synth::DefaultCamera(320, 320); }

// The phantom (default options) along a trajectory, seen by PhantomCamera(), noise on and
// JPEG 85: the frames (frame seeds frame_seed_base + i), the trajectory and the true fold rings.
struct RenderedPhantom {
  std::vector<cv::Mat> frames;
  synth::Trajectory trajectory;
  io::FoldSet folds;
};
inline absl::StatusOr<RenderedPhantom> RenderPhantom(const synth::TrajectoryOptions& to, int frame_seed_base) {
  synth::PhantomOptions po;
  po.parallel = true;
  auto phantom = synth::Phantom::Create(po);
  if (!phantom.ok()) return phantom.status();
  auto traj = synth::MakeTrajectory(to, phantom->centreline());
  if (!traj.ok()) return traj.status();
  const auto rays = synth::CameraRays::Create(PhantomCamera());
  if (!rays.ok()) return rays.status();
  RenderedPhantom out;
  for (size_t i = 0; i < traj->world_from_cam.size(); ++i) {
    auto f = phantom->Render(*rays, traj->world_from_cam[i], frame_seed_base + static_cast<int>(i));
    if (!f.ok()) return f.status();
    out.frames.push_back(synth::JpegRoundTrip(f->image, 85));
  }
  out.trajectory = *std::move(traj);
  out.folds = phantom->FoldRings(360);
  return out;
}

// The rendered phantom as a sequence's metadata (no folder behind it): PhantomCamera(), the
// frames' timestamps, the true poses and fold rings. name: the sequence's name in reports.
inline io::Sequence SequenceOf(const RenderedPhantom& phantom, const std::string& name) {
  io::Sequence seq;
  seq.camera = PhantomCamera();
  seq.info.name = name;
  seq.gt_poses.emplace();
  for (size_t i = 0; i < phantom.frames.size(); ++i) {
    const double t = phantom.trajectory.timestamps_s[i];
    seq.frames.push_back({static_cast<int>(i), t, ""});
    seq.gt_poses->push_back({t, phantom.trajectory.world_from_cam[i]});
  }
  seq.gt_folds = phantom.folds;
  return seq;
}

// A session's model as core/eval reads a reconstruction (relative fold scale).
inline eval::Reconstruction ReconstructionOf(const ReconstructionModel& model) {
  eval::Reconstruction out;
  out.metric_scale = model.metric_scale;
  for (const auto& p : model.trajectory) out.trajectory.push_back({p.timestamp_s, p.world_from_frame});
  out.folds.scale = "relative";
  out.folds.folds = model.folds;
  return out;
}

// bam (default options, or *bam) over a rendered phantom trajectory, scored by core/eval: the
// model, the report, and how many frames were posed. name: the sequence's name in the report.
struct PhantomRun {
  ReconstructionModel model;
  eval::EvalReport report;
  int posed = 0;
};
inline absl::StatusOr<PhantomRun> RunBamOnPhantom(const synth::TrajectoryOptions& to, int frame_seed_base,
                                                  const std::string& name, const BamOptions* bam = nullptr) {
  auto phantom = RenderPhantom(to, frame_seed_base);
  if (!phantom.ok()) return phantom.status();
  const io::Sequence seq = SequenceOf(*phantom, name);
  auto rec = bam != nullptr ? MakeBamReconstructor(seq.camera, LightCalibration{}, *bam)
                            : MakeReconstructor("bam", seq.camera, LightCalibration{}, PipelineOptions{});
  if (!rec.ok()) return rec.status();
  PhantomRun run;
  for (size_t i = 0; i < phantom->frames.size(); ++i) {
    auto r = (*rec)->ProcessFrame({phantom->frames[i], static_cast<int64_t>(i), seq.frames[i].timestamp_s});
    if (!r.ok()) return r.status();
    run.posed += r->has_pose ? 1 : 0;
  }
  run.model = (*rec)->Model();
  auto report = eval::Evaluate(seq, ReconstructionOf(run.model));
  if (!report.ok()) return report.status();
  run.report = *std::move(report);
  return run;
}

// A small version of the evaluation suite (tests/eval_suite.sh): 320 x 320, Xu et al.'s motion 1
// (5 mm forward, 2 deg yaw) over 20 frames, noise and JPEG on, scored by core/eval with the
// scale fitted on fold 0#. The bounds sit just above what the pipeline reaches today (each
// commented), so that a real regression (lost registration, broken depth, lost folds) fails.
class PhantomSessionTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    synth::TrajectoryOptions to;
    to.motion = "1";
    to.num_frames = 20;
    auto phantom = RenderPhantom(to, 1000);
    ASSERT_TRUE(phantom.ok()) << phantom.status();
    seq_ = new io::Sequence(SequenceOf(*phantom, "phantom-m1-320"));
    frames_ = new std::vector<cv::Mat>(std::move(phantom->frames));
  }
  static void TearDownTestSuite() {
    delete seq_;
    delete frames_;
  }
  static eval::EvalReport Run(const std::string& pipeline, const std::string& depth_model,
                              const BamOptions* bam = nullptr) {
    PipelineOptions options;
    options.depth_model = depth_model;
    auto rec = bam != nullptr ? *MakeBamReconstructor(seq_->camera, LightCalibration{}, *bam)
                              : *MakeReconstructor(pipeline, seq_->camera, LightCalibration{}, options);
    for (size_t i = 0; i < frames_->size(); ++i) {
      auto r = rec->ProcessFrame({(*frames_)[i], static_cast<int64_t>(i), seq_->frames[i].timestamp_s});
      EXPECT_TRUE(r.ok()) << r.status();
    }
    auto report = eval::Evaluate(*seq_, ReconstructionOf(rec->Model()));
    EXPECT_TRUE(report.ok()) << report.status();
    if (report.ok()) {
      // The figures the bounds below are set against.
      std::printf("%s %s: matched %d scored %d depth %.1f %% circ %.1f %% trans %.3f mm rot %.3f deg\n",
                  pipeline.c_str(), depth_model.c_str(), report->folds.matched, report->folds.scored_depth,
                  report->folds.depth_error_pct_mean, report->folds.circumference_error_pct_mean,
                  report->motion.translation_error_mm, report->motion.rotation_error_deg);
    }
    return report.ok() ? *report : eval::EvalReport{};
  }
  static inline io::Sequence* seq_ = nullptr;
  static inline std::vector<cv::Mat>* frames_ = nullptr;
};

}  // namespace haustra::pipeline_test
