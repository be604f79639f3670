#include "core/pipeline/bam.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <map>
#include <optional>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/statistics.h"
#include "core/common/travel.h"
#include "core/pipeline/pose_smoother.h"
#include "core/pipeline/stage_timer.h"

namespace haustra {

absl::Status BamOptions::Validate() const {
  if (auto s = frame.Validate(); !s.ok()) return s;
  if (auto s = flow.Validate(); !s.ok()) return s;
  if (auto s = registry.Validate(); !s.ok()) return s;
  if (auto s = motion.Validate(); !s.ok()) return s;
  if (auto s = fusion.Validate(); !s.ok()) return s;
  if (auto s = epipolar.Validate(); !s.ok()) return s;
  if (!(epipolar_grid_fraction > 0.0)) return absl::InvalidArgumentError("epipolar_grid_fraction must be > 0");
  if (!(epipolar_grid_max_off_axis_deg > 0.0))
    return absl::InvalidArgumentError("epipolar_grid_max_off_axis_deg must be > 0");
  if (!(flow_turn_floor_deg >= 0.0)) return absl::InvalidArgumentError("flow_turn_floor_deg must be >= 0");
  if (!(flow_turn_max_rate_deg >= 0.0))
    return absl::InvalidArgumentError("flow_turn_max_rate_deg must be >= 0");
  if (flow_refine_passes < 0) return absl::InvalidArgumentError("flow_refine_passes must be >= 0");
  if (!(flow_refine_min_roll_deg >= 0.0))
    return absl::InvalidArgumentError("flow_refine_min_roll_deg must be >= 0");
  if (!(flow_refine_min_change_deg >= 0.0))
    return absl::InvalidArgumentError("flow_refine_min_change_deg must be >= 0");
  if (!(flow_refine_min_inlier_fraction >= 0.0 && flow_refine_min_inlier_fraction <= 1.0))
    return absl::InvalidArgumentError("flow_refine_min_inlier_fraction must be in [0, 1]");
  if (epipolar_contour_stride < 1) return absl::InvalidArgumentError("epipolar_contour_stride must be >= 1");
  if (!(scale_parallax_exponent >= 0.0 && scale_parallax_exponent <= 4.0))
    return absl::InvalidArgumentError("scale_parallax_exponent must be in [0, 4]");
  if (!(min_triangulation_parallax_rad >= 0.0))
    return absl::InvalidArgumentError("min_triangulation_parallax_rad must be >= 0");
  if (!(correspondence_distance_fraction > 0.0))
    return absl::InvalidArgumentError("correspondence_distance_fraction must be > 0");
  if (correspondence_stride < 1) return absl::InvalidArgumentError("correspondence_stride must be >= 1");
  if (!(min_common_label_fraction >= 0.0 && min_common_label_fraction <= 1.0))
    return absl::InvalidArgumentError("min_common_label_fraction must be in [0, 1]");
  if (!(travel_step_fraction > 0.0 && travel_step_fraction <= 1.0))
    return absl::InvalidArgumentError("travel_step_fraction must be in (0, 1]");
  if (!(max_registration_disagreement_deg > 0.0 && max_registration_disagreement_deg <= 180.0))
    return absl::InvalidArgumentError("max_registration_disagreement_deg must be in (0, 180]");
  if (pose_smoothing_frames < 1) return absl::InvalidArgumentError("pose_smoothing_frames must be >= 1");
  if (!(pose_confidence_sigma_deg > 0.0 && std::isfinite(pose_confidence_sigma_deg)))
    return absl::InvalidArgumentError("pose_confidence_sigma_deg must be > 0");
  if (min_reference_folds < 1) return absl::InvalidArgumentError("min_reference_folds must be >= 1");
  if (ransac_retry_frames < 1) return absl::InvalidArgumentError("ransac_retry_frames must be >= 1");
  if (relocalise_after_lost_frames < 1)
    return absl::InvalidArgumentError("relocalise_after_lost_frames must be >= 1");
  return absl::OkStatus();
}

absl::StatusOr<BamOptions> BamOptionsFrom(const PipelineOptions& options) {
  auto frame = FrameStageOptionsFrom(options);
  if (!frame.ok()) return frame.status();
  BamOptions out;
  out.frame = *frame;
  out.min_common_label_fraction = options.min_common_label_fraction;
  out.seed = options.seed;
  return out;
}

namespace {

// The 3D-3D correspondences of a target's same-label folds with the reference's (Eq. 10):
// reference points (reference camera) and their target partners (target camera), and the number
// of reference folds the target shares.
struct FoldMatches {
  Points3d ref_mm;
  Points3d target_mm;
  int common_folds = 0;
};

// A reference contour point (reference camera) carried into the target by the flow: its unit
// rays in both cameras.
struct FlowRay {
  Eigen::Vector3d ref_mm, ref_ray, target_ray;
};

// A frame's motion against the reference and why it is what it is.
struct FrameMotion {
  std::optional<MotionEstimate> estimate;
  MotionSource source = MotionSource::kNone;
  MotionFailure epipolar_failure = MotionFailure::kNone;
  MotionFailure registration_failure = MotionFailure::kNone;
  std::string epipolar_failure_text;      // the epipolar estimator's own words
  std::string registration_failure_text;  // the 3D-3D registration's
  // The epipolar motion had registered frames against this reference and failed for another
  // reason than too little parallax: the frame becomes the next reference.
  bool epipolar_lost = false;
  // How well the flow's grid rays pin the estimate down (whichever its source); none when they
  // do not (too few inliers at the estimate).
  std::optional<EpipolarUncertainty> uncertainty;
};

// The epipolar grid: pixels every step inside the valid image whose rays are at most
// max_off_axis_deg off the optical axis, and their rays.
void MakeEpipolarGrid(const Camera& camera, const cv::Mat& valid_mask, const BamOptions& options,
                      std::vector<Eigen::Vector2d>* grid_px, Points3d* grid_rays) {
  const double step =
      std::max(2.0, options.epipolar_grid_fraction * std::min(camera.width_px(), camera.height_px()));
  const double min_ray_z = std::cos(options.epipolar_grid_max_off_axis_deg * M_PI / 180.0);
  for (double y = step / 2; y < camera.height_px(); y += step) {
    for (double x = step / 2; x < camera.width_px(); x += step) {
      const Eigen::Vector2d px(x, y);
      if (valid_mask.at<uint8_t>(static_cast<int>(y), static_cast<int>(x)) == 0) continue;
      const auto ray = camera.Unproject(px);
      if (!ray || ray->normalized().z() < min_ray_z) continue;
      grid_px->push_back(px);
      grid_rays->push_back(*ray);
    }
  }
}

// Why the 3D-3D registration gave no motion.
MotionFailure RegistrationFailureOf(const FoldMatches& matches, const MotionOptions& options) {
  if (matches.common_folds == 0) return MotionFailure::kNoCommonFold;
  if (static_cast<int>(matches.ref_mm.size()) < options.min_correspondences)
    return MotionFailure::kTooFewCorrespondences;
  return MotionFailure::kTooFewRegistrationInliers;
}

class BamReconstructor : public Reconstructor {
 public:
  BamReconstructor(const Camera& camera, const LightCalibration& light, BamOptions options)
      : camera_(camera),
        light_(light),
        options_(std::move(options)),
        valid_mask_(camera.ValidMask()),
        min_side_px_(std::min(camera.width_px(), camera.height_px())),
        registry_(options_.registry),
        rng_(static_cast<std::mt19937::result_type>(options_.seed)),
        pose_smoother_(options_.pose_smoothing_frames) {
    MakeEpipolarGrid(camera_, valid_mask_, options_, &grid_px_, &grid_rays_);
  }

  absl::StatusOr<FrameResult> ProcessFrame(const FrameInput& frame) override;
  ReconstructionModel Model() const override { return Model(0); }
  ReconstructionModel Model(int64_t max_trajectory_points) const override;
  std::string_view pipeline_name() const override { return "bam"; }

 private:
  // The steps of ProcessFrame.
  // turn_roll_rad: the roll to turn the target back by (none: the roll carried from the last
  // frames, BamOptions::flow_turned_by_last_roll).
  absl::StatusOr<FlowField> FlowFromReference(const cv::Mat& gray, FrameResult* result,
                                              std::optional<double> turn_roll_rad = std::nullopt);
  // What the flow and the epipolar motion carry from frame to frame (the flow's start and turn,
  // the motion's warm start, the roll and its rate, whether a frame has been registered against
  // the reference): a refinement pass that is not kept restores it.
  struct MotionState {
    FlowField last_flow;
    double flow_turn_rad = 0.0;
    std::optional<Eigen::Isometry3d> last_epipolar_unit;
    std::optional<double> last_roll_rad;
    int64_t last_roll_index = 0;
    double roll_rate_rad = 0.0;
    bool epipolar_registered = false;
  };
  MotionState SaveMotionState() const;
  void RestoreMotionState(const MotionState& state);
  // BamOptions::flow_refine_passes: the flow against the target turned by the motion's own roll,
  // and the frame's matches and motion from it, while the options ask for another pass.
  void RefineFlowByRoll(const cv::Mat& gray, FlowField* flow, FoldMatches* matches, FrameMotion* motion,
                        FrameResult* result);
  void AssignLabels(const FlowField& flow, FrameResult* result);
  FoldMatches MatchFolds(const FrameResult& result, const FlowField& flow) const;
  // The motion and its uncertainty on the epipolar grid.
  // ransac: the epipolar RANSAC runs where the warm starts fail (false: the frame's epipolar
  // motion is then lost at once, for the caller's retreat to a nearer reference).
  FrameMotion EstimateFrameMotion(const FoldMatches& matches, const FlowField& flow, bool ransac = true);
  FrameMotion MotionFromRays(const Points3d& ref_rays, const Points3d& target_rays,
                             const FoldMatches& matches, const FlowField& flow, bool ransac);
  // Eq. 10-11 on the fold matches (draws from the session's generator).
  absl::StatusOr<MotionEstimate> Registration3d(const FoldMatches& matches);
  // *failure: why there is no epipolar motion (kNone when there is one).
  // The epipolar grid's rays and their targets carried by the flow.
  void GridRays(const FlowField& flow, Points3d* ref_rays, Points3d* target_rays) const;
  absl::StatusOr<EpipolarMotion> EpipolarFromFlow(const Points3d& ref_rays, const Points3d& target_rays,
                                                  const FoldMatches& matches, bool ransac,
                                                  std::optional<absl::StatusOr<MotionEstimate>>* registration,
                                                  MotionFailure* failure);
  // The pose's confidence (BamOptions::pose_confidence_sigma_deg) and sigmas into *result.
  void SetPoseConfidence(const FrameMotion& motion, FrameResult* result) const;
  std::optional<double> TranslationScale(const EpipolarMotion& epipolar, const FoldMatches& matches,
                                         const FlowField& flow) const;
  void ApplyMotion(const FrameInput& frame, const FrameMotion& motion, const FoldMatches& matches,
                   FrameResult* result);
  // The last frame posed by the epipolar motion becomes the reference (its pose and labels kept).
  void RetreatReference();
  // A frame without a lumen or contours: its pose from the flow's epipolar motion, if any.
  absl::Status PoseFromFlowAlone(const FrameInput& frame, const FrameFolds& folds, FrameResult* result);
  void SwitchReferenceIfNeeded(const FrameFolds& folds, const FoldMatches& matches, const FrameMotion& motion,
                               const FlowField& flow, FrameResult* result);
  void MakeReference(const FrameFolds& folds, FrameResult* result);
  // The travel meter, its step from the first reference's contours (BamOptions::travel_step_fraction).
  void StartTravel(const std::vector<FoldContour>& contours);

  void Record(const FrameResult& result, const Eigen::Vector3d& lumen_ray);

  Camera camera_;
  LightCalibration light_;
  BamOptions options_;
  cv::Mat valid_mask_;
  int min_side_px_;
  LabelRegistry registry_;
  std::mt19937 rng_;
  std::optional<int64_t> last_index_;
  Lumen last_lumen_;  // the previous frame's, the lumen stage's prior
  int lost_frames_ = 0;  // frames in a row without a pose since the last posed one
  // The last frame posed by the epipolar motion against the reference, for RetreatReference.
  struct PosedFrame {
    int64_t index = 0;
    double timestamp_s = 0.0;
    cv::Mat gray;
    Eigen::Vector3d lumen_ray;
    std::vector<FoldContour> contours;
    Eigen::Isometry3d world_from_frame;
  };
  std::optional<PosedFrame> last_good_;
  // The epipolar grid's pixels and rays (the reference camera is the target camera).
  std::vector<Eigen::Vector2d> grid_px_;
  Points3d grid_rays_;

  // The current reference.
  bool has_reference_ = false;
  int64_t reference_index_ = -1;
  cv::Mat reference_gray_;
  Eigen::Vector3d reference_lumen_ray_ = Eigen::Vector3d::UnitZ();
  std::map<int, FoldContour> reference_folds_;  // label -> fold (points_px, points_cam_mm)
  Eigen::Isometry3d world_from_ref_ = Eigen::Isometry3d::Identity();
  BestOmega best_;
  // The last epipolar motion (unit translation) against the current reference: the next frame's
  // start.
  std::optional<Eigen::Isometry3d> last_epipolar_unit_;
  // The roll (rad, about the optical axis) against the current reference of the last frame the
  // epipolar motion gave one (the reference's own: 0), that frame, and the roll per frame between
  // the last two such frames (kept across a reference switch): the next flow's turn.
  std::optional<double> last_roll_rad_;
  int64_t last_roll_index_ = 0;
  double roll_rate_rad_ = 0.0;
  // The roll (rad) the last flow's target was turned back by (0: not turned), and whether a
  // refinement pass (BamOptions::flow_refine_passes) has been kept against this reference.
  double flow_turn_rad_ = 0.0;
  bool roll_refined_ = false;
  // A frame has been registered by the epipolar motion against the current reference.
  bool epipolar_registered_ = false;
  // The frame whose epipolar RANSAC against the current reference last failed, and why
  // (BamOptions::ransac_retry_frames).
  std::optional<int64_t> ransac_failed_index_;
  MotionFailure ransac_failure_ = MotionFailure::kNone;
  // The last flow from the current reference: the next flow's start (ComputeFlowField's
  // initial_flow), since the displacement grows frame by frame.
  FlowField last_flow_;
  FlowWorkspace flow_workspace_;
  PoseSmoother pose_smoother_;

  // The model: the session's folds (a bounded sample per live label, retired rings) and the
  // trajectory (a deque: it grows by blocks, where a vector's doubling copies the whole
  // trajectory and leaves the old copy in the allocator's retained memory).
  FoldMap folds_{options_.fusion};
  std::deque<TrajectoryPoint> trajectory_;
  // From the session's first reference on (its fold distances set the step).
  std::optional<TravelMeter> travel_;
};

absl::StatusOr<FrameResult> BamReconstructor::ProcessFrame(const FrameInput& frame) {
  if (last_index_ && frame.index <= *last_index_)
    return absl::InvalidArgumentError(absl::StrCat("frame index ", frame.index, " out of order"));
  const StageTimer total;
  auto folds = ReconstructFrameFolds(frame.image, camera_, valid_mask_, light_, options_.frame,
                                     &last_lumen_);
  if (!folds.ok()) return folds.status();
  last_index_ = frame.index;
  last_lumen_ = folds->lumen;

  FrameResult r = FrameResultHeader(frame, *folds, light_);
  r.reference_index = reference_index_;
  auto finish = [&]() -> absl::StatusOr<FrameResult> {
    r.best_omega_index = best_.frame_index;
    r.best_ref_from_frame = best_.ref_from_target;
    r.best_omega_residual_mm = best_.rms_residual;
    if (r.has_pose && travel_) travel_->Add(r.world_from_frame.translation(), r.world_from_frame.linear().col(2));
    if (travel_) {
      r.travel_distance_mm = travel_->travel();
      r.distance_from_start_mm = travel_->distance_from_start();
    }
    r.timings.push_back({"total", total.ms()});
    return r;
  };
  if (folds->status != FrameStatus::kOk) {
    if (has_reference_ && (folds->status == FrameStatus::kNoLumen ||
                           folds->status == FrameStatus::kNoContours)) {
      if (auto posed = PoseFromFlowAlone(frame, *folds, &r); !posed.ok()) return posed;
    }
    return finish();
  }
  r.contours = std::move(folds->contours);

  if (has_reference_ && lost_frames_ >= options_.relocalise_after_lost_frames) {
    // Tracking was lost for several frames: start again here, where the last pose was.
    r.has_pose = true;
    r.world_from_frame = trajectory_.empty() ? world_from_ref_ : trajectory_.back().world_from_frame;
    MakeReference(*folds, &r);
    r.reference_reason = ReferenceReason::kRelocalised;
    r.message = absl::StrCat("new reference after ", lost_frames_,
                             " frames without a pose, posed at the last known pose");
    lost_frames_ = 0;
    for (auto& c : r.contours) c.points_world_mm = Transform(r.world_from_frame, c.points_cam_mm);
    Record(r, folds->lumen_ray);
    return finish();
  }

  if (!has_reference_) {
    // The session's first reference: the world frame.
    r.has_pose = true;
    r.world_from_frame = Eigen::Isometry3d::Identity();
    r.pose_confidence = 1.0;  // the world frame
    MakeReference(*folds, &r);
    StartTravel(r.contours);
    r.reference_reason = ReferenceReason::kFirst;
    for (auto& c : r.contours) c.points_world_mm = c.points_cam_mm;
    Record(r, folds->lumen_ray);
    return finish();
  }

  auto flow = FlowFromReference(folds->gray, &r);
  if (!flow.ok()) return flow.status();
  AssignLabels(*flow, &r);
  StageTimer motion_timer;
  FoldMatches matches = MatchFolds(r, *flow);
  // Where the warm start fails, the retreat below replaces the RANSAC on the long flow.
  const bool can_retreat = epipolar_registered_ && last_good_ && last_good_->index != reference_index_;
  FrameMotion motion = EstimateFrameMotion(matches, *flow, /*ransac=*/!can_retreat);
  r.timings.push_back({"motion", motion_timer.ms()});
  if (motion.epipolar_lost && can_retreat) {
    // The flow from the reference, left behind, no longer gives the epipolar motion: the last
    // frame that it did pose becomes the reference, and this frame is registered against it
    // (a short flow) instead of falling back on the 3D-3D Omega.
    RetreatReference();
    r.reference_index = reference_index_;
    flow = FlowFromReference(folds->gray, &r);
    if (!flow.ok()) return flow.status();
    AssignLabels(*flow, &r);
    motion_timer = StageTimer();
    matches = MatchFolds(r, *flow);
    motion = EstimateFrameMotion(matches, *flow);
    r.timings.push_back({"motion", motion_timer.ms()});
  }
  RefineFlowByRoll(folds->gray, &*flow, &matches, &motion, &r);
  r.motion_source = motion.source;
  r.epipolar_failure = motion.epipolar_failure;
  r.registration_failure = motion.registration_failure;
  if (!motion.estimate) {
    r.status = FrameStatus::kTrackingLost;
    r.message = motion.registration_failure_text;
    ++lost_frames_;
    return finish();
  }
  lost_frames_ = 0;
  ApplyMotion(frame, motion, matches, &r);
  // Recorded before a possible switch (the observations are in the world frame either way).
  Record(r, folds->lumen_ray);
  SwitchReferenceIfNeeded(*folds, matches, motion, *flow, &r);
  if (r.status == FrameStatus::kOk && motion.source == MotionSource::kEpipolar) {
    last_good_ = PosedFrame{r.index, r.timestamp_s, folds->gray.clone(), folds->lumen_ray, r.contours,
                            r.world_from_frame};
  }
  return finish();
}

void BamReconstructor::RetreatReference() {
  FrameFolds folds;
  folds.gray = last_good_->gray;
  folds.lumen_ray = last_good_->lumen_ray;
  FrameResult r;
  r.index = last_good_->index;
  r.timestamp_s = last_good_->timestamp_s;
  r.contours = last_good_->contours;
  r.world_from_frame = last_good_->world_from_frame;
  MakeReference(folds, &r);
}

// Eq. 8-9: the flow from the reference, started from the previous frame's flow from it.
absl::StatusOr<FlowField> BamReconstructor::FlowFromReference(const cv::Mat& gray, FrameResult* result,
                                                              std::optional<double> turn_roll_rad) {
  const StageTimer timer;
  if (!turn_roll_rad && options_.flow_turned_by_last_roll && last_roll_rad_) {
    const double roll_rad = *last_roll_rad_ + roll_rate_rad_ * static_cast<double>(result->index - last_roll_index_);
    const double floor_rad = options_.flow_turn_floor_deg * M_PI / 180.0;
    if (std::abs(roll_rad) >= floor_rad || roll_refined_) turn_roll_rad = roll_rad;
  }
  std::optional<ImageTurn> turn;
  // A roll phi turns the reference's pixels by -phi in the target.
  if (turn_roll_rad) turn = ImageTurn{-*turn_roll_rad, Eigen::Vector2d(camera_.cx_px(), camera_.cy_px())};
  auto flow = ComputeFlowField(reference_gray_, gray, options_.flow, last_flow_, &flow_workspace_, turn);
  result->timings.push_back({"flow", timer.ms()});
  if (flow.ok()) {
    last_flow_ = *flow;
    flow_turn_rad_ = turn_roll_rad.value_or(0.0);
  }
  return flow;
}

BamReconstructor::MotionState BamReconstructor::SaveMotionState() const {
  return MotionState{last_flow_, flow_turn_rad_, last_epipolar_unit_, last_roll_rad_,
                     last_roll_index_, roll_rate_rad_, epipolar_registered_};
}

void BamReconstructor::RestoreMotionState(const MotionState& state) {
  last_flow_ = state.last_flow;
  flow_turn_rad_ = state.flow_turn_rad;
  last_epipolar_unit_ = state.last_epipolar_unit;
  last_roll_rad_ = state.last_roll_rad;
  last_roll_index_ = state.last_roll_index;
  roll_rate_rad_ = state.roll_rate_rad;
  epipolar_registered_ = state.epipolar_registered;
}

void BamReconstructor::RefineFlowByRoll(const cv::Mat& gray, FlowField* flow, FoldMatches* matches,
                                        FrameMotion* motion, FrameResult* result) {
  const double min_roll_rad = options_.flow_refine_min_roll_deg * M_PI / 180.0;
  const double min_change_rad = options_.flow_refine_min_change_deg * M_PI / 180.0;
  for (int pass = 0; pass < options_.flow_refine_passes; ++pass) {
    if (!motion->estimate || motion->source != MotionSource::kEpipolar) return;
    const MotionEstimate& estimate = *motion->estimate;
    const double roll_rad = TwistAboutZRad(estimate.ref_from_target.rotation());
    if (std::abs(roll_rad) < min_roll_rad || std::abs(roll_rad - flow_turn_rad_) < min_change_rad) return;
    if (estimate.inliers < options_.flow_refine_min_inlier_fraction * std::max(1, estimate.correspondences)) return;
    const MotionState kept = SaveMotionState();
    auto turned = FlowFromReference(gray, result, roll_rad);
    if (!turned.ok()) return;  // the same images gave a flow once: kept as it was
    result->timings.back().stage = "flow_refine";
    const StageTimer timer;
    // The pass refines from the last pass's motion (the epipolar warm start); the roll rate stays
    // as the frame's first estimate measured it.
    FoldMatches turned_matches = MatchFolds(*result, *turned);
    FrameMotion turned_motion = EstimateFrameMotion(turned_matches, *turned, /*ransac=*/false);
    result->timings.push_back({"motion_refine", timer.ms()});
    if (!turned_motion.estimate || turned_motion.source != MotionSource::kEpipolar) {
      RestoreMotionState(kept);
      return;
    }
    *flow = *std::move(turned);
    *matches = std::move(turned_matches);
    *motion = std::move(turned_motion);
    roll_refined_ = true;
  }
}

void BamReconstructor::AssignLabels(const FlowField& flow, FrameResult* result) {
  const StageTimer timer;
  std::vector<std::vector<Eigen::Vector2d>> target_px;
  for (const auto& c : result->contours) target_px.push_back(c.points_px);
  const auto labels = registry_.Assign(result->index, target_px, flow, min_side_px_);
  for (size_t i = 0; i < result->contours.size(); ++i) result->contours[i].label = labels[i];
  result->timings.push_back({"registry", timer.ms()});
}

FoldMatches BamReconstructor::MatchFolds(const FrameResult& result, const FlowField& flow) const {
  FoldMatches matches;
  CorrespondenceOptions correspondence;
  correspondence.max_distance_px = options_.correspondence_distance_fraction * min_side_px_;
  for (const auto& c : result.contours) {
    const auto it = reference_folds_.find(c.label);
    if (it == reference_folds_.end()) continue;
    ++matches.common_folds;
    const FoldContour& ref = it->second;
    std::vector<bool> sampled(ref.points_px.size(), false);
    for (size_t i = 0; i < sampled.size(); i += options_.correspondence_stride) sampled[i] = true;
    FoldCorrespondences(ref.points_px, ref.points_cam_mm, sampled, c.points_px, c.points_cam_mm,
                        std::vector<bool>(c.points_px.size(), true), flow, correspondence, &matches.ref_mm,
                        &matches.target_mm, &camera_);
  }
  return matches;
}

absl::StatusOr<MotionEstimate> BamReconstructor::Registration3d(const FoldMatches& matches) {
  if (matches.common_folds == 0) return absl::FailedPreconditionError("no fold in common with the reference");
  return EstimateMotion(matches.ref_mm, matches.target_mm, options_.motion, rng_);
}

FrameMotion BamReconstructor::EstimateFrameMotion(const FoldMatches& matches, const FlowField& flow,
                                                  bool ransac) {
  Points3d ref_rays, target_rays;
  GridRays(flow, &ref_rays, &target_rays);
  FrameMotion out = MotionFromRays(ref_rays, target_rays, matches, flow, ransac);
  if (out.estimate) {
    Eigen::Isometry3d unit = out.estimate->ref_from_target;
    if (unit.translation().norm() > 0.0) unit.translation().normalize();
    out.uncertainty = EpipolarPoseUncertainty(ref_rays, target_rays, unit, options_.epipolar);
  }
  return out;
}

FrameMotion BamReconstructor::MotionFromRays(const Points3d& ref_rays, const Points3d& target_rays,
                                             const FoldMatches& matches, const FlowField& flow, bool ransac) {
  FrameMotion out;
  // The 3D-3D Omega (Eq. 10-11), computed when first needed (a start of the epipolar motion, or
  // the fallback), so that the RANSAC draws from the session's generator only then.
  std::optional<absl::StatusOr<MotionEstimate>> registration;
  MotionFailure epipolar_failure = MotionFailure::kNone;
  auto epipolar = EpipolarFromFlow(ref_rays, target_rays, matches, ransac, &registration, &epipolar_failure);
  // Lost unless it works (cleared below) or there was too little parallax.
  out.epipolar_lost = epipolar_registered_ &&
                      (epipolar.ok() || epipolar.status().code() != absl::StatusCode::kOutOfRange);
  if (!epipolar.ok()) {
    out.epipolar_failure = epipolar_failure;
    out.epipolar_failure_text = std::string(epipolar.status().message());
    // Without the RANSAC the caller retreats to a nearer reference and estimates it again.
    if (!ransac && out.epipolar_lost) return out;
  } else {
    last_epipolar_unit_ = epipolar->ref_from_target_unit;
    const double roll_rad = TwistAboutZRad(last_epipolar_unit_->rotation());
    if (last_roll_rad_ && *last_index_ > last_roll_index_ && options_.flow_turn_roll_rate) {
      const double max_rate_rad = options_.flow_turn_max_rate_deg * M_PI / 180.0;
      roll_rate_rad_ = std::clamp((roll_rad - *last_roll_rad_) / static_cast<double>(*last_index_ - last_roll_index_),
                                  -max_rate_rad, max_rate_rad);
    }
    last_roll_rad_ = roll_rad;
    last_roll_index_ = *last_index_;
    if (const auto scale = TranslationScale(*epipolar, matches, flow)) {
      MotionEstimate m;
      m.ref_from_target = epipolar->ref_from_target_unit;
      m.ref_from_target.translation() *= *scale;
      m.inliers = epipolar->inliers;
      m.correspondences = static_cast<int>(epipolar->inlier_mask.size());  // the grid rays used
      // Residual (Eq. 12): the 3D-3D residual of the same-label points under this motion.
      double sum = 0.0;
      for (size_t i = 0; i < matches.ref_mm.size(); ++i)
        sum += (matches.ref_mm[i] - m.ref_from_target * matches.target_mm[i]).squaredNorm();
      m.rms_residual = matches.ref_mm.empty() ? 0.0 : std::sqrt(sum / matches.ref_mm.size());
      out.estimate = m;
      out.source = MotionSource::kEpipolar;
      out.epipolar_lost = false;
      epipolar_registered_ = true;
      return out;
    }
    out.epipolar_failure = MotionFailure::kTooFewScalePoints;
    out.epipolar_failure_text = "too few contour points for the translation's length";
  }
  if (!registration) registration = Registration3d(matches);
  // The flow's rotation: the epipolar one, or where the parallax is too small for a direction of
  // translation, the rotation that carries the target rays onto the reference rays.
  std::optional<Eigen::Matrix3d> flow_rotation;
  if (epipolar.ok()) {
    flow_rotation = epipolar->ref_from_target_unit.linear();
  } else if (epipolar_failure == MotionFailure::kParallaxTooSmall) {
    flow_rotation = RotationBetweenRays(ref_rays, target_rays);
  }
  if (registration->ok() && flow_rotation) {
    const double disagreement_deg =
        Eigen::AngleAxisd(flow_rotation->transpose() * (**registration).ref_from_target.linear()).angle() * 180.0 / M_PI;
    if (disagreement_deg > options_.max_registration_disagreement_deg) {
      out.registration_failure = MotionFailure::kRegistrationDisagrees;
      out.registration_failure_text =
          absl::StrCat("the 3D-3D rotation is ", absl::SixDigits(disagreement_deg), " deg from the optical flow's");
      return out;
    }
  }
  if (registration->ok()) {
    out.estimate = **registration;
    out.source = MotionSource::kRegistration3d;
    if (epipolar.ok()) {
      // Only the length is missing: the flow's rotation and direction (hundreds of rays) with the
      // length the 3D-3D Omega (a few contour points) has along that direction. A 3D-3D
      // translation against the flow's direction leaves the 3D-3D Omega as it is.
      const Eigen::Vector3d direction = epipolar->ref_from_target_unit.translation().normalized();
      const double along_mm = direction.dot(out.estimate->ref_from_target.translation());
      if (along_mm > 0.0) {
        out.estimate->ref_from_target.linear() = epipolar->ref_from_target_unit.linear();
        out.estimate->ref_from_target.translation() = along_mm * direction;
        out.source = MotionSource::kEpipolarRegistrationLength;
      }
    }
  } else {
    out.registration_failure = RegistrationFailureOf(matches, options_.motion);
    out.registration_failure_text = std::string(registration->status().message());
  }
  return out;
}

// The rotation and the translation's direction from the flow on the epipolar grid, refined from
// the previous frame's motion against this reference, or, for the reference's first target, from
// the 3D-3D Omega (computed into *registration) and from no rotation with a translation towards
// the reference's lumen (the capsule travels along the lumen; the first target's start decides
// the valley of the cost that the later frames' starts stay in). The RANSAC only when the starts
// fail for another reason than too little parallax (the rays' property, which the RANSAC would
// meet too); its work is capped at options_.epipolar.ransac_max_iterations minimal sets.
void BamReconstructor::GridRays(const FlowField& flow, Points3d* ref_rays, Points3d* target_rays) const {
  for (size_t g = 0; g < grid_px_.size(); ++g) {
    const auto target_ray = camera_.Unproject(grid_px_[g] + flow.At(grid_px_[g]));
    if (!target_ray) continue;
    ref_rays->push_back(grid_rays_[g]);
    target_rays->push_back(*target_ray);
  }
}

absl::StatusOr<EpipolarMotion> BamReconstructor::EpipolarFromFlow(
    const Points3d& ref_rays, const Points3d& target_rays, const FoldMatches& matches, bool ransac,
    std::optional<absl::StatusOr<MotionEstimate>>* registration, MotionFailure* failure) {
  std::vector<Eigen::Isometry3d> starts;
  if (last_epipolar_unit_) {
    starts.push_back(*last_epipolar_unit_);
  } else {
    *registration = Registration3d(matches);
    if ((*registration)->ok()) starts.push_back((**registration)->ref_from_target);
    Eigen::Isometry3d towards_lumen = Eigen::Isometry3d::Identity();
    towards_lumen.translation() = reference_lumen_ray_.normalized();
    starts.push_back(towards_lumen);
  }
  auto epipolar = RefineEpipolarFromStarts(ref_rays, target_rays, starts, options_.epipolar);
  if (epipolar.ok()) return epipolar;
  if (epipolar.status().code() == absl::StatusCode::kOutOfRange) {
    *failure = MotionFailure::kParallaxTooSmall;
    return epipolar;
  }
  if (!ransac) {
    *failure = MotionFailure::kTooFewEpipolarInliers;
    return absl::FailedPreconditionError(
        absl::StrCat("the warm start did not fit (", epipolar.status().message(), ")"));
  }
  if (ransac_failed_index_ && *last_index_ - *ransac_failed_index_ < options_.ransac_retry_frames) {
    *failure = ransac_failure_;
    return absl::FailedPreconditionError(absl::StrCat(
        "the epipolar RANSAC against this reference failed at frame ", *ransac_failed_index_,
        " and runs again from frame ", *ransac_failed_index_ + options_.ransac_retry_frames));
  }
  EpipolarRansacSummary summary;
  epipolar = EstimateEpipolarMotion(ref_rays, target_rays, options_.epipolar, &summary);
  *failure = summary.failure;
  if (!epipolar.ok() && *failure == MotionFailure::kNone) *failure = MotionFailure::kTooFewEpipolarInliers;
  if (epipolar.ok()) {
    ransac_failed_index_.reset();
  } else {
    ransac_failed_index_ = *last_index_;
    ransac_failure_ = *failure;
  }
  return epipolar;
}

// The translation's length under a unit epipolar motion: the parallax-weighted median of the
// brightness distance over the unit-baseline triangulated distance, over the matched contour
// points (the reference point's ray and its matched target contour point's ray: the target's
// contour is detected in the target image, so its radial position is the true one, where the
// flow falls short near the rim), or, where fewer than epipolar.min_points of them are
// epipolar inliers, over the reference contour points carried by the flow. nullopt when those
// are too few too.
std::optional<double> BamReconstructor::TranslationScale(const EpipolarMotion& epipolar,
                                                         const FoldMatches& matches, const FlowField& flow) const {
  const Eigen::Isometry3d& unit = epipolar.ref_from_target_unit;
  // (brightness / triangulated distance, parallax^exponent) of one pair of rays.
  auto add_ratio = [&](const Eigen::Vector3d& ref_mm, const Eigen::Vector3d& ref_ray,
                       const Eigen::Vector3d& target_ray, std::vector<std::pair<double, double>>* ratios) {
    double parallax = 0.0;
    const double unit_distance = TriangulateAlongReferenceRay(ref_ray, target_ray, unit, &parallax);
    if (unit_distance <= 0.0 || parallax < options_.min_triangulation_parallax_rad) return;
    ratios->emplace_back(ref_mm.norm() / unit_distance, std::pow(parallax, options_.scale_parallax_exponent));
  };
  Points3d matched_ref, matched_target;
  for (size_t i = 0; i < matches.ref_mm.size(); ++i) {
    matched_ref.push_back(matches.ref_mm[i].normalized());
    matched_target.push_back(matches.target_mm[i].normalized());
  }
  std::vector<std::pair<double, double>> ratios;
  const std::vector<bool> matched_inliers = EpipolarInliers(matched_ref, matched_target, unit, options_.epipolar);
  for (size_t i = 0; i < matched_ref.size(); ++i)
    if (matched_inliers[i]) add_ratio(matches.ref_mm[i], matched_ref[i], matched_target[i], &ratios);
  if (static_cast<int>(ratios.size()) < options_.epipolar.min_points) {
    ratios.clear();
    std::vector<FlowRay> flow_rays;
    Points3d flow_ref, flow_target;
    for (const auto& [label, ref] : reference_folds_) {
      for (size_t i = 0; i < ref.points_px.size(); i += options_.epipolar_contour_stride) {
        const auto target_ray = camera_.Unproject(ref.points_px[i] + flow.At(ref.points_px[i]));
        if (!target_ray) continue;
        flow_rays.push_back({ref.points_cam_mm[i], ref.points_cam_mm[i].normalized(), *target_ray});
        flow_ref.push_back(flow_rays.back().ref_ray);
        flow_target.push_back(*target_ray);
      }
    }
    const std::vector<bool> flow_inliers = EpipolarInliers(flow_ref, flow_target, unit, options_.epipolar);
    for (size_t k = 0; k < flow_rays.size(); ++k) {
      if (!flow_inliers[k]) continue;
      add_ratio(flow_rays[k].ref_mm, flow_rays[k].ref_ray, flow_rays[k].target_ray, &ratios);
    }
  }
  if (static_cast<int>(ratios.size()) < options_.epipolar.min_points) return std::nullopt;
  return WeightedMedian(std::move(ratios));
}

// The frame's pose: its Omega smoothed over the last frames, chained into the world; the best
// Omega (Eq. 12); the contours in the reference and world frames.
void BamReconstructor::ApplyMotion(const FrameInput& frame, const FrameMotion& motion, const FoldMatches& matches,
                                   FrameResult* r) {
  const MotionEstimate& estimate = *motion.estimate;
  r->has_pose = true;
  r->ref_from_frame = pose_smoother_.Add(frame.timestamp_s, estimate.ref_from_target);
  r->world_from_frame = world_from_ref_ * r->ref_from_frame;
  r->omega_residual_mm = estimate.rms_residual;
  r->omega_inliers = estimate.inliers;
  SetPoseConfidence(motion, r);
  best_.Offer(frame.index, estimate);
  for (auto& c : r->contours) {
    c.points_ref_mm = Transform(r->ref_from_frame, c.points_cam_mm);
    c.points_world_mm = Transform(r->world_from_frame, c.points_cam_mm);
  }
  r->status = FrameStatus::kOk;
  const std::string source =
      motion.source == MotionSource::kEpipolar ? ", epipolar motion"
      : motion.source == MotionSource::kEpipolarRegistrationLength
          ? absl::StrCat(", epipolar rotation and direction, 3D-3D length (epipolar: ", motion.epipolar_failure_text, ")")
      : motion.epipolar_failure_text.empty() ? ", 3D-3D motion"
                                             : absl::StrCat(", 3D-3D motion (epipolar: ", motion.epipolar_failure_text, ")");
  r->message = absl::StrCat(matches.common_folds, " of ", reference_folds_.size(), " reference folds in common", source);
}

void BamReconstructor::SetPoseConfidence(const FrameMotion& motion, FrameResult* r) const {
  r->pose_confidence = 0.0;
  r->pose_rotation_sigma_deg = 0.0;
  r->pose_direction_sigma_deg = 0.0;
  if (!motion.uncertainty || motion.uncertainty->usable_rays == 0) return;
  const EpipolarUncertainty& u = *motion.uncertainty;
  constexpr double kDegPerRad = 180.0 / M_PI;
  r->pose_rotation_sigma_deg = u.rotation_sigma_rad * kDegPerRad;
  r->pose_direction_sigma_deg = u.direction_sigma_rad * kDegPerRad;
  const double sigma2_deg2 = r->pose_rotation_sigma_deg * r->pose_rotation_sigma_deg +
                             r->pose_direction_sigma_deg * r->pose_direction_sigma_deg;
  const double ref2 = options_.pose_confidence_sigma_deg * options_.pose_confidence_sigma_deg;
  const double inlier_fraction = static_cast<double>(u.inliers) / u.usable_rays;
  r->pose_confidence = inlier_fraction / (1.0 + sigma2_deg2 / ref2);
}

absl::Status BamReconstructor::PoseFromFlowAlone(const FrameInput& frame, const FrameFolds& folds,
                                                 FrameResult* r) {
  auto flow = FlowFromReference(folds.gray, r);
  if (!flow.ok()) return flow.status();
  const StageTimer motion_timer;
  const FoldMatches no_matches;
  const FrameMotion motion = EstimateFrameMotion(no_matches, *flow);
  r->timings.push_back({"motion", motion_timer.ms()});
  r->motion_source = motion.source;
  r->epipolar_failure = motion.epipolar_failure;
  if (!motion.estimate || motion.source != MotionSource::kEpipolar) {
    ++lost_frames_;
    return absl::OkStatus();
  }
  lost_frames_ = 0;
  const FrameStatus status = r->status;
  ApplyMotion(frame, motion, no_matches, r);
  r->status = status;
  r->message = absl::StrCat(folds.message, "; pose from the optical flow alone");
  Record(*r, folds.lumen_ray);  // the pose only: the frame has no contours
  return absl::OkStatus();
}

// A registered frame becomes the next reference when too few of the reference's folds are left,
// or when the epipolar motion was lost: the flow from a reference left far behind fails, and the
// next frames are registered against this one.
void BamReconstructor::SwitchReferenceIfNeeded(const FrameFolds& folds, const FoldMatches& matches,
                                               const FrameMotion& motion, const FlowField& flow, FrameResult* r) {
  const double common_fraction =
      reference_folds_.empty() ? 0.0 : static_cast<double>(matches.common_folds) / reference_folds_.size();
  ReferenceReason reason = ReferenceReason::kNone;
  const int frame_folds = static_cast<int>(r->contours.size());
  if (common_fraction < options_.min_common_label_fraction &&
      frame_folds >= options_.min_reference_folds && frame_folds > matches.common_folds) {
    reason = ReferenceReason::kFewCommonFolds;
  } else if (motion.epipolar_lost) {
    reason = ReferenceReason::kEpipolarLost;
  }
  if (reason == ReferenceReason::kNone) return;
  // The median flow of the reference's contour points, for the message.
  std::vector<double> flow_px;
  for (const auto& [label, ref] : reference_folds_)
    for (const auto& px : ref.points_px) flow_px.push_back(flow.At(px).norm());
  double median_flow_px = 0.0;
  if (!flow_px.empty()) {
    std::nth_element(flow_px.begin(), flow_px.begin() + flow_px.size() / 2, flow_px.end());
    median_flow_px = flow_px[flow_px.size() / 2];
  }
  const size_t previous_folds = reference_folds_.size();
  MakeReference(folds, r);  // ref_from_frame becomes the identity; world_from_frame chains
  r->reference_reason = reason;
  r->message = absl::StrCat("new reference (", matches.common_folds, " of the previous reference's ",
                            previous_folds, " folds left, median flow ", median_flow_px, " px)");
}

void BamReconstructor::MakeReference(const FrameFolds& folds, FrameResult* r) {
  std::vector<LabelledContour2d> contours;
  for (const auto& c : r->contours) contours.push_back({c.label, c.points_px});
  const auto labels = registry_.SetReference(r->index, std::move(contours));
  reference_folds_.clear();
  for (size_t i = 0; i < r->contours.size(); ++i) {
    r->contours[i].label = labels[i];
    reference_folds_[labels[i]] = r->contours[i];
  }
  reference_lumen_ray_ = folds.lumen_ray;
  reference_gray_ = folds.gray.clone();
  reference_index_ = r->index;
  world_from_ref_ = r->world_from_frame;
  has_reference_ = true;
  best_.Reset();
  last_good_.reset();
  last_epipolar_unit_.reset();
  last_roll_rad_ = 0.0;
  last_roll_index_ = r->index;
  roll_refined_ = false;
  epipolar_registered_ = false;
  ransac_failed_index_.reset();
  last_flow_ = FlowField();
  pose_smoother_.Restart(r->timestamp_s);
  r->status = FrameStatus::kReference;
  r->reference_index = r->index;
  r->ref_from_frame = Eigen::Isometry3d::Identity();
  for (auto& c : r->contours) c.points_ref_mm = c.points_cam_mm;
}

void BamReconstructor::StartTravel(const std::vector<FoldContour>& contours) {
  std::vector<double> distances;
  for (const auto& c : contours)
    for (const auto& p : c.points_cam_mm) distances.push_back(p.norm());
  const double median = distances.empty() ? 1.0 : Median(std::move(distances));
  travel_.emplace(options_.travel_step_fraction * (median > 0.0 ? median : 1.0));
}

void BamReconstructor::Record(const FrameResult& r, const Eigen::Vector3d& lumen_ray) {
  trajectory_.push_back({r.index, r.timestamp_s, r.world_from_frame});
  for (const auto& c : r.contours) {
    FoldObservation o;
    o.frame_index = r.index;
    o.points_world_mm = c.points_world_mm;
    o.lumen_axis_world = r.world_from_frame.linear() * lumen_ray;
    o.camera_centre_world = r.world_from_frame.translation();
    o.closed = c.closed;
    folds_.Add(c.label, std::move(o));
  }
  folds_.EndFrame(trajectory_.size());
}

ReconstructionModel BamReconstructor::Model(int64_t max_trajectory_points) const {
  ReconstructionModel m;
  m.metric_scale = light_.known;
  const int64_t poses = static_cast<int64_t>(trajectory_.size());
  m.session_pose_count = poses;
  m.trajectory_stride = TrajectoryStride(poses, max_trajectory_points);
  m.trajectory = StridedPoses(trajectory_, m.trajectory_stride);
  if (travel_) {
    m.travel_distance_mm = travel_->travel();
    m.distance_from_start_mm = travel_->distance_from_start();
  }
  m.folds = folds_.Rings(trajectory_.size());
  return m;
}

}  // namespace

absl::StatusOr<std::unique_ptr<Reconstructor>> MakeBamReconstructor(const Camera& camera,
                                                                    const LightCalibration& light,
                                                                    const BamOptions& options) {
  if (auto s = options.Validate(); !s.ok()) return s;
  return std::unique_ptr<Reconstructor>(new BamReconstructor(camera, light, options));
}

}  // namespace haustra
