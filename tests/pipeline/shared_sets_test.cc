// The bam pipeline, default options, on images we did not render (issue 13): a Blender Cycles
// sequence with pose, fold and lumen truth (../shared/data/blender-dev/dev-roll), a real
// colonoscope recording of C3VD's silicone colon (../shared/data/real/c3vd-desc-19, no truth;
// every frame shows the lumen) and real sinus endoscopy (../shared/data/real/sinus-endoscopy-35,
// with the rotations of a structure-from-motion run). The bounds sit at the figures reached, so that a regression
// shows; skipped when the shared data is not there.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "core/eval/metrics.h"
#include "core/io/sequence_reader.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/pipelines.h"

namespace haustra {
namespace {

struct SessionRun {
  io::Sequence sequence;
  std::vector<FrameResult> results;
  eval::Reconstruction reconstruction;
};

// Streams every frame of the shared set `name` through a bam session (default options, or
// *options); false when the set is missing.
bool RunShared(const std::string& name, SessionRun* run, const BamOptions* options = nullptr) {
  const std::string dir = (std::filesystem::path(HAUSTRA_SHARED_DATA_DIR) / name).string();
  if (!std::filesystem::exists(dir + "/camera.yaml")) return false;
  auto seq = io::ReadSequence(dir);
  EXPECT_TRUE(seq.ok()) << seq.status();
  if (!seq.ok()) return false;
  run->sequence = *seq;
  auto rec = options != nullptr ? MakeBamReconstructor(seq->camera, LightCalibration{}, *options)
                                : MakeReconstructor("bam", seq->camera, LightCalibration{}, PipelineOptions{});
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
  // Reaches 0.45 (1.05 before the flow was computed against the target turned back by the
  // predicted roll, the roll half lost; the paper's detector: 1.45). The last frame's error moves
  // by +-0.3 deg with such changes (0.19 with the turn but no roll rate) while the mean over the
  // frames of the error since frame 0 stays at 0.34 deg (0.61 before the turn).
  EXPECT_LT(report->motion.rotation_error_deg, 0.6);
  ASSERT_TRUE(report->trajectory.ate_sim3.has_value());
  EXPECT_LT(report->trajectory.ate_sim3->rmse_mm, 0.15);  // reaches 0.125 (0.11 before the turn)
}

// dev-lobes: 24 frames at 320 x 320 in a bent three-lobed tube. Its far folds are lobed rings
// around a lumen off their centres, found by step 6 of the contours.
TEST(SharedSets, BamOnBlenderLobesHoldsTheFarLobedFolds) {
  SessionRun run;
  if (!RunShared("blender-dev/dev-lobes", &run)) GTEST_SKIP() << "shared data not found";
  auto report = eval::Evaluate(run.sequence, run.reconstruction);
  ASSERT_TRUE(report.ok()) << report.status();
  const eval::FrontEndMetrics& f = report->front_end;
  std::printf("dev-lobes: posed %d, folds %d of %d GT, %d of %d rings matched\n", f.posed,
              f.fold_recall_matched, f.fold_recall_gt, f.fold_precision_matched,
              f.fold_precision_rings);
  EXPECT_EQ(f.posed, 24);
  ASSERT_EQ(f.fold_recall_gt, 5);         // within 150 mm
  EXPECT_GE(f.fold_recall_matched, 4);   // reaches 4 (3 while a ring passing near the lumen's
                                         // centre was taken for one that does not hold it)
  EXPECT_EQ(f.fold_precision_matched, f.fold_precision_rings);  // 4 of 4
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

// The rotations (world_from_cam, quaternions x y z w after the positions) of the SfM poses in a
// ROS-style motion.yaml; empty when the file is missing.
std::vector<Eigen::Matrix3d> ReadSfmRotations(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  const std::string s = text.str();
  const std::regex number(R"(\b[xyzw]: (-?[0-9.eE+-]+))");
  std::vector<double> values;
  for (auto it = std::sregex_iterator(s.begin(), s.end(), number); it != std::sregex_iterator(); ++it)
    values.push_back(std::stod((*it)[1].str()));
  std::vector<Eigen::Matrix3d> out;
  for (size_t i = 0; i + 7 <= values.size(); i += 7)
    out.push_back(Eigen::Quaterniond(values[i + 6], values[i + 3], values[i + 4], values[i + 5]).normalized().toRotationMatrix());
  return out;
}

// sinus-endoscopy-35: 35 real in-vivo frames at 1920 x 1080 with specularities and blur, and no
// colon folds (the contours found are the tissue's own edges). extra/motion.yaml holds an SfM
// run's poses of unknown scale, whose rotations are a scale-free check: each posed frame's
// rotation from frame 0 stays near the SfM's (5 deg over the sequence). A 3D-3D registration of
// one spurious contour once turned the capsule by 170 deg here.
TEST(SharedSets, BamOnSinusKeepsEveryPoseNearTheSfmRotation) {
  SessionRun run;
  if (!RunShared("real/sinus-endoscopy-35", &run)) GTEST_SKIP() << "shared data not found";
  const std::vector<Eigen::Matrix3d> sfm = ReadSfmRotations(
      (std::filesystem::path(HAUSTRA_SHARED_DATA_DIR) / "real/sinus-endoscopy-35/extra/motion.yaml").string());
  ASSERT_EQ(sfm.size(), run.results.size());
  ASSERT_TRUE(run.results[0].has_pose);
  int posed = 0;
  double max_error_deg = 0.0;
  for (size_t i = 0; i < run.results.size(); ++i) {
    const FrameResult& r = run.results[i];
    if (!r.has_pose) continue;
    ++posed;
    const Eigen::Matrix3d sfm_rel = sfm[0].transpose() * sfm[i];
    const Eigen::Matrix3d est_rel = run.results[0].world_from_frame.linear().transpose() * r.world_from_frame.linear();
    max_error_deg = std::max(max_error_deg, Eigen::AngleAxisd(sfm_rel.transpose() * est_rel).angle() * 180.0 / M_PI);
  }
  std::printf("sinus-endoscopy-35: posed %d of 35, largest rotation error against the SfM %.2f deg\n", posed,
              max_error_deg);
  EXPECT_GE(posed, 30);            // reaches 30
  EXPECT_LT(max_error_deg, 5.0);   // reaches 3.1
}

// On dev-back's return leg the epipolar RANSAC against one reference fails frame after frame
// (its flow has too few rays that agree). A failed RANSAC runs against the same reference again
// only ransac_retry_frames later: the frames between say so, carry the failure's reason and are
// posed as the failed RANSAC left them (the 3D-3D Omega), so on this set every pose is the one
// that running the RANSAC on every frame gives.
TEST(SharedSets, FailedRansacRunsAgainAfterRetryFrames) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  const int retry = options.ransac_retry_frames;
  ASSERT_GE(retry, 2);
  SessionRun deferred_run, every_run;
  if (!RunShared("blender-dev/dev-back", &deferred_run, &options)) GTEST_SKIP() << "dev-back not in the shared data";
  options.ransac_retry_frames = 1;
  ASSERT_TRUE(RunShared("blender-dev/dev-back", &every_run, &options));
  const std::vector<FrameResult>& deferred = deferred_run.results;
  const std::vector<FrameResult>& every = every_run.results;
  ASSERT_EQ(deferred.size(), every.size());
  ASSERT_FALSE(deferred.empty());
  int skipped = 0;
  for (size_t i = 0; i < deferred.size(); ++i) {
    const FrameResult& d = deferred[i];
    const FrameResult& e = every[i];
    EXPECT_EQ(e.message.find("runs again from frame"), std::string::npos) << e.message;
    if (d.message.find("runs again from frame") != std::string::npos) {
      ++skipped;
      // The last RANSAC against this reference failed at most ransac_retry_frames - 1 frames ago.
      bool failed_recently = false;
      for (size_t k = i - 1; k > 0 && k + retry > i; --k) {
        if (deferred[k].reference_index != d.reference_index) break;
        if (deferred[k].epipolar_failure == d.epipolar_failure &&
            deferred[k].message.find("runs again") == std::string::npos)
          failed_recently = true;
      }
      EXPECT_TRUE(failed_recently) << "frame " << d.index << ": " << d.message;
      EXPECT_NE(d.epipolar_failure, MotionFailure::kNone);
      EXPECT_EQ(d.motion_source, MotionSource::kRegistration3d) << d.message;
    }
    ASSERT_EQ(d.has_pose, e.has_pose) << "frame " << d.index;
    EXPECT_EQ(d.reference_index, e.reference_index) << "frame " << d.index;
    if (d.has_pose) {
      EXPECT_TRUE(d.world_from_frame.isApprox(e.world_from_frame, 1e-9)) << "frame " << d.index;
    }
  }
  EXPECT_GE(skipped, 2);
}

}  // namespace
}  // namespace haustra
