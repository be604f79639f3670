// The bam pipeline on rendered phantom sequences (and SimCol3D's): registration, fold
// measurement and motion against the truth, the motion's source and its fallback, reference
// switches and the pose chaining across them, independence of sessions.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/eval/metrics.h"
#include "core/io/sequence_reader.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/pipelines.h"
#include "tests/pipeline/phantom_session.h"

namespace haustra {
namespace {

using pipeline_test::PhantomCamera;
using pipeline_test::PhantomSessionTest;
using pipeline_test::RenderPhantom;

TEST(BamOptions, ValidateRejectsBadReferenceRules) {
  EXPECT_TRUE(BamOptions().Validate().ok());
  // Each case: one option out of its range, the rest at their defaults.
  const std::vector<std::pair<std::string, std::function<void(BamOptions*)>>> bad = {
      {"min_reference_folds 0", [](BamOptions* o) { o->min_reference_folds = 0; }},
      {"relocalise_after_lost_frames 0", [](BamOptions* o) { o->relocalise_after_lost_frames = 0; }},
      {"max_registration_disagreement_deg 0", [](BamOptions* o) { o->max_registration_disagreement_deg = 0.0; }},
      {"max_registration_disagreement_deg -1", [](BamOptions* o) { o->max_registration_disagreement_deg = -1.0; }},
      {"max_registration_disagreement_deg 181", [](BamOptions* o) { o->max_registration_disagreement_deg = 181.0; }},
      {"flow_turn_floor_deg -0.1", [](BamOptions* o) { o->flow_turn_floor_deg = -0.1; }},
      {"flow_turn_max_rate_deg -1", [](BamOptions* o) { o->flow_turn_max_rate_deg = -1.0; }},
      {"flow_refine_passes -1", [](BamOptions* o) { o->flow_refine_passes = -1; }},
      {"flow_refine_min_roll_deg -0.1", [](BamOptions* o) { o->flow_refine_min_roll_deg = -0.1; }},
      {"flow_refine_min_change_deg -0.1", [](BamOptions* o) { o->flow_refine_min_change_deg = -0.1; }},
      {"flow_refine_min_inlier_fraction -0.1", [](BamOptions* o) { o->flow_refine_min_inlier_fraction = -0.1; }},
      {"flow_refine_min_inlier_fraction 1.1", [](BamOptions* o) { o->flow_refine_min_inlier_fraction = 1.1; }},
  };
  for (const auto& [name, set] : bad) {
    BamOptions options;
    set(&options);
    EXPECT_FALSE(options.Validate().ok()) << name;
  }
}

TEST_F(PhantomSessionTest, BamRegistersEveryFrameAndMeasuresFoldsAndMotion) {
  const eval::EvalReport report = Run("bam", "near_light");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  // The near folds are found (the far ones crowd within the matching angle near the lumen).
  EXPECT_GE(report.folds.matched, 4);
  EXPECT_GE(report.folds.scored_depth, 3);
  EXPECT_LT(report.folds.depth_error_pct_mean, 10.0);            // reaches 8.4
  EXPECT_LT(report.folds.circumference_error_pct_mean, 7.0);     // reaches 4.9 (18.3 with
                                                                 // the rings as observed)
  // Motion over the 20 frames; absolute bounds.
  ASSERT_TRUE(report.motion.available);
  // Reaches 0.096 mm / 0.074 deg (the 3D-3D Omega alone: 0.71 mm / 0.49 deg).
  EXPECT_LT(report.motion.translation_error_mm, 0.13);
  EXPECT_LT(report.motion.rotation_error_deg, 0.09);
  EXPECT_GT(report.motion.t_est_mm.z(), 1.0);  // forward
}

// A frame whose lumen cannot be seen (here its shadows lifted to the wall's gray, a fifth of
// their texture kept) is still posed
// from the flow against the reference, keeps its own status, adds no fold to the model, and the
// frames after it are registered as before.
TEST_F(PhantomSessionTest, FrameWithoutLumenIsPosedFromTheFlow) {
  auto rec = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, PipelineOptions{});
  constexpr size_t kHidden = 6;
  for (size_t i = 0; i < frames_->size(); ++i) {
    cv::Mat image = (*frames_)[i];
    if (i == kHidden) {
      cv::Mat lifted, hidden;  // a new image: the suite's frames are shared by its tests
      image.convertTo(lifted, CV_32F);
      cv::Mat dark = lifted < 110.0f;
      cv::Mat raised = 110.0f + 0.2f * (lifted - 110.0f);
      raised.copyTo(lifted, dark);
      lifted.convertTo(hidden, CV_8U);
      image = hidden;
    }
    auto r = rec->ProcessFrame({image, static_cast<int64_t>(i), seq_->frames[i].timestamp_s});
    ASSERT_TRUE(r.ok()) << r.status();
    if (i == kHidden) {
      EXPECT_EQ(r->status, FrameStatus::kNoLumen) << r->message;
      EXPECT_TRUE(r->has_pose) << r->message << "; epipolar: " << MotionFailureName(r->epipolar_failure);
      EXPECT_EQ(r->motion_source, MotionSource::kEpipolar);
      EXPECT_TRUE(r->contours.empty());
      // Its pose follows the truth as its neighbours' do: forward, little rotation.
      EXPECT_GT(r->ref_from_frame.translation().z(), 0.0);
    } else if (i > 0) {
      EXPECT_EQ(r->status, FrameStatus::kOk) << "frame " << i << ": " << r->message;
    }
  }
  const ReconstructionModel model = rec->Model();
  ASSERT_EQ(model.trajectory.size(), frames_->size());
  EXPECT_EQ(model.trajectory[kHidden].index, static_cast<int64_t>(kHidden));
}

// The translation's length triangulated on the flow rays (BamOptions::
// scale_from_matched_contours = false): DIS's short flow at the rim, where the near fold lies,
// shortens it; the same rotation.

TEST_F(PhantomSessionTest, BamResultsDoNotDependOnOtherSessions) {
  PipelineOptions options;
  auto alone = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  auto a = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  auto b = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  const int n = 8;
  for (int i = 0; i < n; ++i) ASSERT_TRUE(alone->ProcessFrame({(*frames_)[i], i, i * 0.2}).ok());
  for (int i = 0; i < n; ++i) {
    // b sees the frames in reverse: other images and other flows between a's calls.
    ASSERT_TRUE(b->ProcessFrame({(*frames_)[frames_->size() - 1 - i], i, i * 0.2}).ok());
    ASSERT_TRUE(a->ProcessFrame({(*frames_)[i], i, i * 0.2}).ok());
  }
  const auto ta = a->Model().trajectory, tb = alone->Model().trajectory;
  ASSERT_EQ(ta.size(), tb.size());
  for (size_t i = 0; i < ta.size(); ++i)
    EXPECT_TRUE(ta[i].world_from_frame.matrix() == tb[i].world_from_frame.matrix()) << "frame " << i;
}

TEST_F(PhantomSessionTest, BamFallsBackTo3d3dWhenTooFewEpipolarRays) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.epipolar_grid_max_off_axis_deg = 5.0;
  auto rec = MakeBamReconstructor(seq_->camera, LightCalibration{}, options);
  ASSERT_TRUE(rec.ok()) << rec.status();
  int registered = 0;
  for (int i = 0; i < 6; ++i) {
    auto r = (*rec)->ProcessFrame({(*frames_)[i], i, seq_->frames[i].timestamp_s});
    ASSERT_TRUE(r.ok()) << r.status();
    if (i == 0 || r->status != FrameStatus::kOk) continue;
    ++registered;
    EXPECT_EQ(r->motion_source, MotionSource::kRegistration3d) << r->message;
    EXPECT_EQ(r->epipolar_failure, MotionFailure::kTooFewEpipolarInliers) << r->message;
    EXPECT_EQ(r->registration_failure, MotionFailure::kNone);
  }
  EXPECT_EQ(registered, 5);
}

// A frame whose flow gives the rotation but no epipolar motion (too little parallax for the
// translation's direction, or too few contour points for its length) takes the 3D-3D Omega only
// if its rotation is within max_registration_disagreement_deg of the flow's. With a parallax
// floor of 0.05 rad the phantom's first targets are such frames, their two rotations a fraction
// of a degree apart: the default bound keeps them, a bound below that refuses the first with
// kRegistrationDisagrees.
TEST_F(PhantomSessionTest, ThreeDThreeDOmegaNeedsTheFlowsRotation) {
  auto first_guarded = [&](const BamOptions& options, FrameResult* out) {
    auto rec = MakeBamReconstructor(seq_->camera, LightCalibration{}, options);
    ASSERT_TRUE(rec.ok()) << rec.status();
    for (int i = 0; i < 10; ++i) {
      auto r = (*rec)->ProcessFrame({(*frames_)[i], i, seq_->frames[i].timestamp_s});
      ASSERT_TRUE(r.ok()) << r.status();
      const bool flow_rotation = r->epipolar_failure == MotionFailure::kParallaxTooSmall ||
                                 r->epipolar_failure == MotionFailure::kTooFewScalePoints;
      if (i > 0 && flow_rotation) {
        *out = *std::move(r);
        return;
      }
    }
    FAIL() << "no frame of the first 10 lacked only the epipolar motion's direction or length";
  };
  FrameResult kept, refused;
  BamOptions defaults = *BamOptionsFrom(PipelineOptions{});
  defaults.epipolar.min_median_parallax_rad = 0.05;
  first_guarded(defaults, &kept);
  EXPECT_EQ(kept.status, FrameStatus::kOk) << kept.message;
  EXPECT_EQ(kept.motion_source, MotionSource::kRegistration3d);
  EXPECT_EQ(kept.epipolar_failure, MotionFailure::kParallaxTooSmall);
  EXPECT_TRUE(kept.has_pose);
  BamOptions strict = defaults;
  strict.max_registration_disagreement_deg = 1e-6;
  first_guarded(strict, &refused);
  EXPECT_EQ(refused.index, kept.index);
  EXPECT_EQ(refused.status, FrameStatus::kTrackingLost);
  EXPECT_FALSE(refused.has_pose);
  EXPECT_EQ(refused.registration_failure, MotionFailure::kRegistrationDisagrees);
  EXPECT_NE(refused.message.find("deg from the optical flow's"), std::string::npos) << refused.message;
}

// Where the flow gives the rotation and the translation's direction but too few contour points
// triangulate for its length (here: a triangulation parallax floor no ray reaches), the frame
// takes the flow's rotation and direction with the 3D-3D Omega's length along that direction
// (kEpipolarRegistrationLength): its rotation is the epipolar motion's of the same frame with the
// length found (the same flow, refined from the same start). The translations are not compared:
// the pose smoother blends each with the previous frames', whose lengths differ.
TEST_F(PhantomSessionTest, MissingLengthTakesTheFlowsRotationAndTheRegistrationsLength) {
  BamOptions defaults = *BamOptionsFrom(PipelineOptions{});
  BamOptions no_length = defaults;
  no_length.min_triangulation_parallax_rad = 10.0;
  auto with = MakeBamReconstructor(seq_->camera, LightCalibration{}, defaults);
  auto without = MakeBamReconstructor(seq_->camera, LightCalibration{}, no_length);
  ASSERT_TRUE(with.ok()) << with.status();
  ASSERT_TRUE(without.ok()) << without.status();
  int hybrid = 0;
  for (int i = 0; i < 10; ++i) {
    auto a = (*with)->ProcessFrame({(*frames_)[i], i, seq_->frames[i].timestamp_s});
    auto b = (*without)->ProcessFrame({(*frames_)[i], i, seq_->frames[i].timestamp_s});
    ASSERT_TRUE(a.ok()) << a.status();
    ASSERT_TRUE(b.ok()) << b.status();
    if (i == 0) continue;
    EXPECT_EQ(b->epipolar_failure, MotionFailure::kTooFewScalePoints) << b->message;
    if (b->motion_source != MotionSource::kEpipolarRegistrationLength) continue;
    ++hybrid;
    EXPECT_EQ(b->status, FrameStatus::kOk) << b->message;
    EXPECT_NE(b->message.find("3D-3D length"), std::string::npos) << b->message;
    ASSERT_EQ(a->motion_source, MotionSource::kEpipolar) << a->message;
    const double rotation_deg =
        Eigen::AngleAxisd(a->ref_from_frame.linear().transpose() * b->ref_from_frame.linear()).angle() * 180.0 / M_PI;
    EXPECT_LT(rotation_deg, 1e-6) << "frame " << i;
    EXPECT_GT(b->ref_from_frame.translation().norm(), 0.0) << "frame " << i;
  }
  EXPECT_GE(hybrid, 5);
}

// A fast forward motion (24 mm in 30 frames, 3x the suite's speed): the flow from a reference
// left far behind loses the epipolar motion. With BamOptions::new_reference_when_tracking_lost
// the frame where it is lost becomes the next reference, and no frame falls back to the 3D-3D
// Omega after the epipolar motion has worked; without it the later frames do.

TEST_F(PhantomSessionTest, PaperDepthModelRuns) {
  const eval::EvalReport report = Run("bam", "paper");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  // Four folds, every ring one of them (a fifth match, 85 % off in depth, was a second edge of
  // the nearest fold's step, ContourOptions::doubled_edge_max_gap_fraction).
  EXPECT_GE(report.folds.matched, 4);
  EXPECT_EQ(report.folds.rec_unmatched, 0);
  EXPECT_LT(report.folds.depth_error_pct_mean, 10.0);          // reaches 6.9
  EXPECT_LT(report.folds.circumference_error_pct_mean, 6.0);   // reaches 3.3
  ASSERT_TRUE(report.motion.available);
  // The rotation is the flow's (no depth in it); the translation's length comes from the depth.
  // The 3D-3D Omega reached 0.10: over these 20 frames the paper model's depth errs by 25 %.
  EXPECT_LT(report.motion.translation_error_mm, 0.18);  // reaches 0.146
  EXPECT_LT(report.motion.rotation_error_deg, 0.09);   // reaches 0.074 (0.33 with the 3D-3D Omega)
}

// A fast forward motion (24 mm in 30 frames, 3x the suite's speed) rendered once: the flow from
// a reference left far behind loses the epipolar motion, and references switch.
class FastPhantomTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    synth::TrajectoryOptions to;
    to.motion = "custom";
    to.num_frames = 30;
    to.translation_mm = Eigen::Vector3d(0.0, 0.0, 24.0);
    to.rotation_deg = Eigen::Vector3d(0.0, 2.0, 0.0);
    auto phantom = RenderPhantom(to, 2000);
    ASSERT_TRUE(phantom.ok()) << phantom.status();
    phantom_ = new pipeline_test::RenderedPhantom(*std::move(phantom));
  }
  static void TearDownTestSuite() { delete phantom_; }
  // Runs bam over the frames; every result in order.
  static std::vector<FrameResult> Run(std::unique_ptr<Reconstructor>* model_out = nullptr) {
    auto rec = MakeReconstructor("bam", PhantomCamera(), LightCalibration{}, PipelineOptions{});
    EXPECT_TRUE(rec.ok()) << rec.status();
    std::vector<FrameResult> out;
    for (size_t i = 0; i < phantom_->frames.size(); ++i) {
      auto r = (*rec)->ProcessFrame({phantom_->frames[i], static_cast<int64_t>(i), phantom_->trajectory.timestamps_s[i]});
      EXPECT_TRUE(r.ok()) << r.status();
      if (r.ok()) out.push_back(*std::move(r));
    }
    if (model_out != nullptr) *model_out = *std::move(rec);
    return out;
  }
  static inline pipeline_test::RenderedPhantom* phantom_ = nullptr;
};

// Where the epipolar motion against a reference left behind is lost, the last frame it posed
// becomes the reference (an earlier frame: reference_index goes back) and the frame is registered
// against that one, so no frame falls back to the 3D-3D Omega once the epipolar motion has
// worked, and the reference does change on this pass.
TEST_F(FastPhantomTest, LostEpipolarMotionRetreatsToTheLastPosedFrame) {  // and pose confidence
  bool tracked = false;
  int fallbacks = 0, switches = 0, retreats = 0;
  int64_t reference = 0;
  for (const FrameResult& r : Run()) {
    EXPECT_TRUE(r.has_pose) << "frame " << r.index << ": " << r.message;
    // Each pose says how far it can be trusted: in [0, 1], 1 for the world frame, 0 for a pose
    // taken over from the last posed frame, above 0 for an epipolar pose (its rays agree).
    EXPECT_GE(r.pose_confidence, 0.0) << "frame " << r.index;
    EXPECT_LE(r.pose_confidence, 1.0) << "frame " << r.index;
    EXPECT_GE(r.pose_rotation_sigma_deg, 0.0);
    EXPECT_GE(r.pose_direction_sigma_deg, 0.0);
    if (r.index == 0) {
      EXPECT_EQ(r.pose_confidence, 1.0);
    }
    if (r.reference_reason == ReferenceReason::kRelocalised) {
      EXPECT_EQ(r.pose_confidence, 0.0);
    }
    if (r.motion_source == MotionSource::kEpipolar) {
      EXPECT_GT(r.pose_confidence, 0.0) << "frame " << r.index;
    }
    if (r.motion_source == MotionSource::kEpipolar) tracked = true;
    if (r.index > 0 && r.reference_reason != ReferenceReason::kNone) {
      ++switches;
      EXPECT_EQ(r.status, FrameStatus::kReference);
      EXPECT_EQ(r.reference_index, r.index);
    } else if (r.reference_index != reference) {
      ++retreats;
      EXPECT_LT(r.reference_index, r.index);
      EXPECT_GT(r.reference_index, reference);
    }
    reference = r.reference_index;
    if (tracked && r.status == FrameStatus::kOk && r.motion_source == MotionSource::kRegistration3d) ++fallbacks;
  }
  EXPECT_EQ(fallbacks, 0);
  EXPECT_GE(switches + retreats, 1);
}

// Poses chain across the reference switches: every frame's world_from_frame follows the truth,
// after the switches as before them (the trajectory's shape after a similarity, ATE; and the
// last frame's position along the path).
TEST_F(FastPhantomTest, PosesChainAcrossReferenceSwitches) {
  std::unique_ptr<Reconstructor> rec;
  const std::vector<FrameResult> results = Run(&rec);
  int switches = 0;  // references after the first: new ones and retreats to a posed frame
  for (size_t i = 1; i < results.size(); ++i)
    switches += results[i].reference_index != results[i - 1].reference_index;
  ASSERT_GE(switches, 1);
  const ReconstructionModel model = rec->Model();
  ASSERT_EQ(model.trajectory.size(), phantom_->frames.size());
  Points3d est, gt;
  const Eigen::Isometry3d gt_world_from_first = phantom_->trajectory.world_from_cam.front();
  for (size_t i = 0; i < model.trajectory.size(); ++i) {
    est.push_back(model.trajectory[i].world_from_frame.translation());
    gt.push_back((gt_world_from_first.inverse() * phantom_->trajectory.world_from_cam[i]).translation());
  }
  const auto ate = eval::ComputeAte(est, gt, /*with_scale=*/true);
  ASSERT_TRUE(ate.ok()) << ate.status();
  std::printf("fast phantom: %d reference switches, ATE (Sim(3)) %.3f mm over a %.1f mm path\n", switches,
              ate->rmse_mm, eval::PathLength(gt));
  EXPECT_LT(ate->rmse_mm, 0.3);  // reaches 0.24
  // The last frame's rotation: 2 deg of yaw in all.
  const Eigen::Matrix3d gt_rotation = (gt_world_from_first.inverse() * phantom_->trajectory.world_from_cam.back()).linear();
  EXPECT_LT(RotationAngleDeg(gt_rotation.transpose() * model.trajectory.back().world_from_frame.linear()),
            0.7);  // reaches 0.60
}

// GetModel's model of a long session: every k-th pose and the last, copied from the session's
// trajectory, the same poses as the full model strided, and the same folds.
TEST_F(FastPhantomTest, ModelWithATrajectoryLimitHoldsEveryKthPoseAndTheLast) {
  std::unique_ptr<Reconstructor> rec;
  Run(&rec);
  const ReconstructionModel full = rec->Model();
  const int64_t n = static_cast<int64_t>(full.trajectory.size());
  ASSERT_GE(n, 8);
  EXPECT_EQ(full.trajectory_stride, 1);
  EXPECT_EQ(full.session_pose_count, n);
  const int64_t limit = n / 3;
  const ReconstructionModel strided = rec->Model(limit);
  const int64_t k = TrajectoryStride(n, limit);
  ASSERT_GT(k, 1);
  EXPECT_EQ(strided.trajectory_stride, k);
  EXPECT_EQ(strided.session_pose_count, n);
  ASSERT_LE(static_cast<int64_t>(strided.trajectory.size()), limit);
  const std::vector<int64_t> indices = StridedIndices(n, k);
  ASSERT_EQ(strided.trajectory.size(), indices.size());
  for (size_t i = 0; i < indices.size(); ++i) {
    const TrajectoryPoint& want = full.trajectory[static_cast<size_t>(indices[i])];
    EXPECT_EQ(strided.trajectory[i].index, want.index);
    EXPECT_TRUE(strided.trajectory[i].world_from_frame.isApprox(want.world_from_frame, 0.0));
  }
  EXPECT_EQ(strided.trajectory.back().index, full.trajectory.back().index);
  ASSERT_EQ(strided.folds.size(), full.folds.size());
  for (size_t i = 0; i < full.folds.size(); ++i) EXPECT_EQ(strided.folds[i].label, full.folds[i].label);
  // The interface's own striding of Model() gives the same.
  const ReconstructionModel by_default = rec->Reconstructor::Model(limit);
  ASSERT_EQ(by_default.trajectory.size(), strided.trajectory.size());
  for (size_t i = 0; i < indices.size(); ++i)
    EXPECT_EQ(by_default.trajectory[i].index, strided.trajectory[i].index);
  EXPECT_EQ(rec->Model(n).trajectory.size(), full.trajectory.size());  // within the limit: all
}

TEST(TrajectoryStrideTest, TheLeastStrideThatFitsAndTheLastPose) {
  EXPECT_EQ(TrajectoryStride(10, 0), 1);   // no limit
  EXPECT_EQ(TrajectoryStride(10, 10), 1);  // fits
  EXPECT_EQ(TrajectoryStride(10, 4), 3);   // 0, 3, 6, 9
  EXPECT_EQ(TrajectoryStride(11, 4), 4);   // 0, 3, 6, 9 and 10 would be 5: 0, 4, 8, 10
  EXPECT_EQ(StridedIndices(10, 3), (std::vector<int64_t>{0, 3, 6, 9}));
  EXPECT_EQ(StridedIndices(11, 4), (std::vector<int64_t>{0, 4, 8, 10}));
  EXPECT_TRUE(StridedIndices(0, 3).empty());
  for (int64_t n = 1; n < 200; n += 7) {
    for (int64_t limit = 2; limit < 40; limit += 5) {
      const std::vector<int64_t> idx = StridedIndices(n, TrajectoryStride(n, limit));
      EXPECT_LE(static_cast<int64_t>(idx.size()), std::max<int64_t>(limit, 1)) << n << " " << limit;
      EXPECT_EQ(idx.back(), n - 1);
    }
  }
}

// The travel distance along the 24 mm pass (a slow yaw, across reference switches): every
// update carries it, it never shrinks, it is the trajectory's path within the tremor it leaves
// out, and on a pass forward the distance from the start keeps up with it; the model carries
// the last update's.
TEST_F(FastPhantomTest, TravelDistanceFollowsThePass) {
  std::unique_ptr<Reconstructor> rec;
  const std::vector<FrameResult> results = Run(&rec);
  ASSERT_EQ(results.size(), phantom_->frames.size());
  EXPECT_EQ(results.front().travel_distance_mm, 0.0);
  for (size_t i = 1; i < results.size(); ++i) {
    EXPECT_GE(results[i].travel_distance_mm, results[i - 1].travel_distance_mm) << "frame " << i;
  }
  const ReconstructionModel model = rec->Model();
  Points3d path;
  for (const TrajectoryPoint& p : model.trajectory) path.push_back(p.world_from_frame.translation());
  const double path_length = eval::PathLength(path);
  const FrameResult& last = results.back();
  std::printf("fast phantom: travel %.3f, from the start %.3f, trajectory path %.3f (session units)\n",
              last.travel_distance_mm, last.distance_from_start_mm, path_length);
  EXPECT_GT(last.travel_distance_mm, 0.9 * path_length);
  EXPECT_LE(last.travel_distance_mm, path_length + 1e-9);  // counted steps are a subset of the path
  EXPECT_GT(last.distance_from_start_mm, 0.95 * last.travel_distance_mm);
  EXPECT_EQ(model.travel_distance_mm, last.travel_distance_mm);
  EXPECT_EQ(model.distance_from_start_mm, last.distance_from_start_mm);
}

// Issue 14 item 2, roll: 10 mm forward with an 8 deg roll over 20 frames. The flow alone (DIS
// and the variational refinement) catches about half of a roll on the phantom's round folds, so
// the roll since each reference came out at half (4.0 deg; rotation error 4.4 deg, translation
// 12.5 %); with the flow computed against the target turned back by the previous frame's roll
// (BamOptions::flow_turned_by_last_roll, flow_turn_roll_rate) the roll is followed: 7.2 deg,
// error 0.8 deg, translation 3.9 %; with the flow turned again within the frame
// (flow_refine_passes) 7.35 deg, error 0.65 deg, translation 4.5 %.
TEST(RollingPhantom, TheRollIsFollowed) {
  synth::TrajectoryOptions to;
  to.motion = "custom";
  to.num_frames = 20;
  to.translation_mm = Eigen::Vector3d(0.0, 0.0, 10.0);
  to.rotation_deg = Eigen::Vector3d(0.0, 0.0, 8.0);
  auto run = pipeline_test::RunBamOnPhantom(to, 4000, "phantom-roll");
  ASSERT_TRUE(run.ok()) << run.status();
  EXPECT_EQ(run->posed, to.num_frames);
  const eval::EvalReport* report = &run->report;
  ASSERT_TRUE(report->motion.available);
  std::printf("rolling phantom: roll %.2f of %.2f deg, rotation error %.2f deg, translation %.1f %%\n",
              report->motion.r_est_deg.z(), report->motion.r_gt_deg.z(), report->motion.rotation_error_deg,
              report->motion.translation_error_pct.value_or(-1.0));
  EXPECT_GT(report->motion.r_est_deg.z(), 0.65 * report->motion.r_gt_deg.z());
  EXPECT_LT(report->motion.rotation_error_deg, 3.0);
}

// Issue 14 item 2, a slow roll: 10 mm forward with a 1.6 deg roll over 20 frames, below
// BamOptions::flow_turn_floor_deg for most of the reference's life. The flow alone catches a
// quarter of it (0.41 deg; rotation error 1.31 deg, translation 7.2 %); with the flow computed
// again against the target turned by the frame's own roll (BamOptions::flow_refine_passes) the
// roll is followed: 1.08 deg, error 0.55 deg, translation 2.9 %.
TEST(RollingPhantom, ASlowRollIsFollowedByTheTurnedFlow) {
  synth::TrajectoryOptions to;
  to.motion = "custom";
  to.num_frames = 20;
  to.translation_mm = Eigen::Vector3d(0.0, 0.0, 10.0);
  to.rotation_deg = Eigen::Vector3d(0.0, 0.0, 1.6);
  BamOptions one_flow;
  one_flow.flow_refine_passes = 0;
  const BamOptions turned;
  auto without = pipeline_test::RunBamOnPhantom(to, 4100, "phantom-slow-roll", &one_flow);
  auto with = pipeline_test::RunBamOnPhantom(to, 4100, "phantom-slow-roll", &turned);
  ASSERT_TRUE(without.ok()) << without.status();
  ASSERT_TRUE(with.ok()) << with.status();
  EXPECT_EQ(with->posed, to.num_frames);
  const eval::MotionMetrics& one = without->report.motion;
  const eval::MotionMetrics& two = with->report.motion;
  ASSERT_TRUE(one.available);
  ASSERT_TRUE(two.available);
  std::printf("slow roll: roll %.2f (one flow) and %.2f (turned flow) of %.2f deg, rotation error %.2f and %.2f deg\n",
              one.r_est_deg.z(), two.r_est_deg.z(), two.r_gt_deg.z(), one.rotation_error_deg, two.rotation_error_deg);
  EXPECT_GT(two.r_est_deg.z(), 0.6 * two.r_gt_deg.z());
  EXPECT_LT(two.rotation_error_deg, 0.8);
  EXPECT_LT(two.rotation_error_deg, one.rotation_error_deg);
}

// Issue 15: a pass forward and back through the same folds (120 mm forward and back over 400
// frames, with the long motion's roll and tremor). The folds passed on the way in go out of
// view, retire, and come back into view on the way out under new labels, where the trajectory
// has drifted since: the model holds each GT fold it holds once, and no ring that is none of
// them (each ring matched in the camera of its first frame, ScoreModelPass).
TEST(LongPhantomPass, TheModelHoldsEachFoldOnceAfterAPassForwardAndBack) {
  synth::TrajectoryOptions to;
  to.motion = "long";
  to.num_frames = 400;
  to.long_distance_mm = 120.0;
  auto run = pipeline_test::RunBamOnPhantom(to, 3000, "phantom-long-400");
  ASSERT_TRUE(run.ok()) << run.status();
  const ReconstructionModel& model = run->model;
  const eval::EvalReport* report = &run->report;
  const eval::ModelPassMetrics& mp = report->model_pass;
  ASSERT_TRUE(mp.available);
  std::printf("long pass: GT folds seen %d, held once %d, more %d, not %d; rings %d, unmatched %d\n",
              mp.gt_seen, mp.held_once, mp.held_more, mp.not_held, mp.rings, mp.rings_unmatched);
  for (const eval::ModelPassMetrics::Fold& f : mp.seen_folds) {
    std::printf("  GT fold %d held by %zu ring(s)", f.gt_id, f.held_by.size());
    for (int label : f.held_by) {
      for (const RegisteredFold& ring : model.folds) {
        if (ring.label == label) std::printf(" [%d: frames %ld-%ld]", label, ring.first_frame, ring.last_frame);
      }
    }
    std::printf("\n");
  }
  // The folds nearest the start (GT folds 0-2) go out of view behind the capsule on the way in
  // and come back into view on the way out: each is held by one ring, which spans the pass.
  // Measured: GT folds 0-2 each one ring of frames 0-399; of the 10 GT folds seen, 9 held
  // once, 1 not held (a far fold, 0.2-1 px from a neighbour's ring: issue 13's recall); 9
  // rings, none matching no fold (with one flow per frame, BamOptions::flow_refine_passes 0:
  // 7 held once, 3 not held, 8 rings, one matching none). With a fold's sample densest in its last views (before
  // FoldMap's even stride) 5 were held once, one by two rings observed together, 4 not held.
  // Without the test of a label found again against the last views of the one lost just
  // before it, GT fold 7 is held by two rings, of frames 105-271 and 277-287. Without the
  // revisits (FusionOptions::revisit_check_observations) no ring spans the pass.
  std::map<int, std::pair<int64_t, int64_t>> span;
  for (const RegisteredFold& ring : model.folds) span[ring.label] = {ring.first_frame, ring.last_frame};
  for (const eval::ModelPassMetrics::Fold& f : mp.seen_folds) {
    if (f.gt_id > 2) continue;
    ASSERT_EQ(f.held_by.size(), 1u) << "GT fold " << f.gt_id;
    const auto [first, last] = span[f.held_by.front()];
    EXPECT_LT(first, 50) << "GT fold " << f.gt_id;
    EXPECT_GT(last, 350) << "GT fold " << f.gt_id;
  }
  // No GT fold is held by two rings observed over disjoint spans of frames (two rings observed
  // over the same frames are two contours of those frames).
  for (const eval::ModelPassMetrics::Fold& f : mp.seen_folds) {
    for (size_t i = 0; i < f.held_by.size(); ++i) {
      for (size_t j = i + 1; j < f.held_by.size(); ++j) {
        const auto [first_i, last_i] = span[f.held_by[i]];
        const auto [first_j, last_j] = span[f.held_by[j]];
        EXPECT_TRUE(first_i <= last_j && first_j <= last_i)
            << "GT fold " << f.gt_id << " held by rings " << f.held_by[i] << " and " << f.held_by[j]
            << " seen over disjoint frames";
      }
    }
  }
  EXPECT_LE(mp.rings_unmatched, 1);
  EXPECT_EQ(mp.rings_not_scored, 0);
}

// SimCol3D (another renderer, a pinhole camera; ../shared/data/real/simcol3d-10, with true
// poses): the first target's start towards the lumen keeps the motion out of the
// rotation-for-translation valley that the 3D-3D start alone led into (2.28 deg, 12.9 %).
TEST(SharedData, BamOnSimCol3dFollowsTheTrueRotation) {
  const std::string dir = std::string(HAUSTRA_SHARED_DATA_DIR) + "/real/simcol3d-10";
  if (!std::filesystem::exists(dir + "/camera.yaml")) GTEST_SKIP() << "shared data not found at " << dir;
  auto seq = io::ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  auto rec = MakeReconstructor("bam", seq->camera, LightCalibration{}, PipelineOptions{});
  ASSERT_TRUE(rec.ok()) << rec.status();
  for (size_t i = 0; i < seq->frames.size(); ++i) {
    auto image = io::ReadFrame(*seq, static_cast<int>(i));
    ASSERT_TRUE(image.ok()) << image.status();
    auto r = (*rec)->ProcessFrame({*image, static_cast<int64_t>(i), seq->frames[i].timestamp_s});
    ASSERT_TRUE(r.ok()) << r.status();
  }
  eval::Reconstruction out;
  for (const auto& p : (*rec)->Model().trajectory) out.trajectory.push_back({p.timestamp_s, p.world_from_frame});
  auto report = eval::Evaluate(*seq, out);
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("simcol3d-10: %d frames, rotation error %.3f deg, translation %.1f %%\n",
              report->trajectory.frames_reconstructed, report->motion.rotation_error_deg,
              report->motion.translation_error_pct.value_or(-1.0));
  EXPECT_EQ(report->trajectory.frames_reconstructed, 10);
  ASSERT_TRUE(report->motion.available);
  // Reaches 0.39 deg of a true 1.02 deg (0.80 before frame 7 was registered against frame 6
  // instead of falling back to the 3D-3D Omega when the flow from frame 0 was lost).
  EXPECT_LT(report->motion.rotation_error_deg, 0.5);
  ASSERT_TRUE(report->motion.translation_error_pct.has_value());
  EXPECT_LT(*report->motion.translation_error_pct, 4.0);  // reaches 2.5
}

}  // namespace
}  // namespace haustra
