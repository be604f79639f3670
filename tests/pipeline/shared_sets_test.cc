// The bam pipeline, default options, on images we did not render (issue 13): a Blender Cycles
// sequence with pose, fold and lumen truth (../shared/data/blender-dev/dev-roll) and a real
// colonoscope recording of C3VD's silicone colon (../shared/data/real/c3vd-desc-19, no truth;
// every frame shows the lumen). The bounds sit at the figures reached, so that a regression
// shows; skipped when the shared data is not there.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "core/eval/metrics.h"
#include "core/io/sequence_reader.h"
#include "core/pipeline/pipelines.h"

namespace haustra {
namespace {

struct SessionRun {
  io::Sequence sequence;
  std::vector<FrameResult> results;
  eval::Reconstruction reconstruction;
};

// Streams every frame of the shared set `name` through a default bam session; false (with a
// skip) when the set is missing.
bool RunShared(const std::string& name, SessionRun* run) {
  const std::string dir = (std::filesystem::path(HAUSTRA_SHARED_DATA_DIR) / name).string();
  if (!std::filesystem::exists(dir + "/camera.yaml")) return false;
  auto seq = io::ReadSequence(dir);
  EXPECT_TRUE(seq.ok()) << seq.status();
  if (!seq.ok()) return false;
  run->sequence = *seq;
  auto rec = MakeReconstructor("bam", seq->camera, LightCalibration{}, PipelineOptions{});
  EXPECT_TRUE(rec.ok()) << rec.status();
  if (!rec.ok()) return false;
  for (size_t i = 0; i < seq->frames.size(); ++i) {
    auto image = io::ReadFrame(*seq, static_cast<int>(i));
    EXPECT_TRUE(image.ok()) << image.status();
    if (!image.ok()) return false;
    auto r = (*rec)->ProcessFrame({*image, static_cast<int64_t>(i), seq->frames[i].timestamp_s});
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) return false;
    eval::FrameRecord record;
    record.timestamp_s = r->timestamp_s;
    record.lumen_found = r->lumen.found;
    record.lumen_centre_px = r->lumen.centre_px;
    record.has_pose = r->has_pose;
    run->reconstruction.frames.push_back(record);
    run->results.push_back(*std::move(r));
  }
  const ReconstructionModel model = (*rec)->Model();
  for (const auto& p : model.trajectory) run->reconstruction.trajectory.push_back({p.timestamp_s, p.world_from_frame});
  run->reconstruction.folds.frame = "world";
  run->reconstruction.folds.scale = "relative";
  run->reconstruction.folds.folds = model.folds;
  return true;
}

// dev-roll: 24 frames at 320 x 320, 8 mm forward with a 4 deg roll in a three-lobed tube.
TEST(SharedSets, BamOnBlenderRollFindsTheLumenFoldsAndMotion) {
  SessionRun run;
  if (!RunShared("blender-dev/dev-roll", &run)) GTEST_SKIP() << "shared data not found";
  auto report = eval::Evaluate(run.sequence, run.reconstruction);
  ASSERT_TRUE(report.ok()) << report.status();
  const eval::FrontEndMetrics& f = report->front_end;
  std::printf("dev-roll: lumen %d of %d right (median %.1f px off), posed %d, folds %d of %d GT, "
              "%d of %d rings matched; rotation error %.3f deg, ATE %.3f mm\n",
              f.lumen_right, f.lumen_truth_frames, f.lumen_centre_error_median_px.value_or(-1.0),
              f.posed, f.fold_recall_matched, f.fold_recall_gt, f.fold_precision_matched,
              f.fold_precision_rings, report->motion.rotation_error_deg,
              report->trajectory.ate_sim3 ? report->trajectory.ate_sim3->rmse_mm : -1.0);
  ASSERT_EQ(f.lumen_truth_frames, 24);
  EXPECT_EQ(f.lumen_right, 24);
  EXPECT_LT(*f.lumen_centre_error_median_px, 4.0);  // reaches 1.7 (the paper's detector: 1.7)
  EXPECT_EQ(f.posed, 24);
  EXPECT_GE(f.fold_recall_matched, 3);   // of 5 within 150 mm
  EXPECT_EQ(f.fold_precision_matched, f.fold_precision_rings);  // 4 of 4 rings (3 of 4 before
                                                                 // the level-set spill test)
  EXPECT_LT(report->motion.rotation_error_deg, 1.3);  // reaches 1.05 (the paper's detector: 1.45)
  ASSERT_TRUE(report->trajectory.ate_sim3.has_value());
  EXPECT_LT(report->trajectory.ate_sim3->rmse_mm, 0.15);  // reaches 0.11
}

// c3vd-desc-19: 19 frames of a real colonoscope (338 x 270, Kannala-Brandt), the lumen large
// and cut by the image's lower border. No truth: every frame shows the lumen, its centre moves
// little between frames (the paper's detector jumped 224 px), and every frame is posed.
TEST(SharedSets, BamOnC3vdFindsTheLumenOnEveryFrameAndPosesThem) {
  SessionRun run;
  if (!RunShared("real/c3vd-desc-19", &run)) GTEST_SKIP() << "shared data not found";
  ASSERT_EQ(run.results.size(), 19u);
  int found = 0, posed = 0;
  double max_jump_px = 0.0;
  for (size_t i = 0; i < run.results.size(); ++i) {
    const FrameResult& r = run.results[i];
    found += r.lumen.found;
    posed += r.has_pose;
    if (i > 0 && r.lumen.found && run.results[i - 1].lumen.found) {
      max_jump_px = std::max(max_jump_px, (r.lumen.centre_px - run.results[i - 1].lumen.centre_px).norm());
    }
    if (r.lumen.found) {
      EXPECT_GT(r.lumen.confidence, 0.0) << "frame " << i;
      EXPECT_LE(r.lumen.confidence, 1.0) << "frame " << i;
    }
  }
  const double min_side_px = std::min(run.sequence.camera.width_px(), run.sequence.camera.height_px());
  std::printf("c3vd-desc-19: lumen %d of 19, posed %d, largest centre jump %.1f px\n", found, posed,
              max_jump_px);
  EXPECT_EQ(found, 19);
  EXPECT_EQ(posed, 19);
  EXPECT_LT(max_jump_px, 0.15 * min_side_px);  // reaches 32 px = 0.12 of 270
}

}  // namespace
}  // namespace haustra
