// The `bam` pipeline (Xu et al., "brightness and motion"). Per frame: the single-frame stages
// (frame_stages.h: lumen, contours, back-projection, brightness depth); then, against the
// session's reference frame, the optical flow (Eq. 8-9), the label registry, the rigid motion
// Omega = ref_from_frame, the best Omega (Eq. 12) and the registered model (fusion.h; Eq. 13
// read as fusion).
//
// The motion: the rotation and the direction of the translation from the epipolar geometry of
// the flow on a grid of rays (epipolar.h; rays only, so the brightness depth's per-fold errors
// stay out of the rotation), refined from the previous frame's motion, or for a reference's
// first target from the 3D-3D Omega and from a translation towards the lumen; the length of
// the translation from the brightness depth of the reference contours, triangulated on the
// matched target contour rays. The 3D-3D registration (registration.h; Eq. 10-11) is the
// fallback when the epipolar motion fails. Each pose is smoothed over the last frames
// (pose_smoother.h).
//
// Long sessions: when fewer than min_common_label_fraction of the reference's labels are found
// in a registered frame (and it holds more folds than it shares, at least min_reference_folds),
// or when the epipolar motion that had registered frames is lost, that frame becomes the next
// reference; poses chain into the world frame (the first reference camera) and labels persist
// across the switch. A frame whose motion fails is kTrackingLost (no pose); the reference
// stays, until relocalise_after_lost_frames such frames in a row make the next frame with folds
// a new reference at the last known pose. A frame without a lumen or without contours is posed
// from the flow alone (the epipolar motion, its length from the reference contours carried by
// the flow) and adds nothing to the model.
#pragma once

#include <cstdint>
#include <memory>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/pipeline/epipolar.h"
#include "core/pipeline/flow.h"
#include "core/pipeline/frame_stages.h"
#include "core/pipeline/fusion.h"
#include "core/pipeline/reconstructor.h"
#include "core/pipeline/registration.h"
#include "core/pipeline/registry.h"

namespace haustra {

struct BamOptions {
  FrameStageOptions frame;
  FlowOptions flow;
  RegistryOptions registry;
  // The 3D-3D registration (Eq. 10-11): a start of the epipolar motion and its fallback.
  MotionOptions motion;
  // The epipolar motion: 5 LM iterations per refinement (a start from the previous frame's
  // motion converges in a few).
  EpipolarOptions epipolar = [] {
    EpipolarOptions o;
    o.refine_iterations = 5;
    return o;
  }();
  FusionOptions fusion;
  // Spacing of the grid of flow samples for the epipolar geometry, fraction of
  // min(width, height), > 0 (0.05 = 16 px at 320 x 320).
  double epipolar_grid_fraction = 0.05;
  // Only grid rays at most this far off the optical axis enter the epipolar geometry, deg, > 0
  // (180 = all): near the fisheye rim the near wall is stretched radially as the capsule
  // approaches it, which the patch flow does not follow.
  double epipolar_grid_max_off_axis_deg = 50.0;
  // The flow from the reference is computed against the target turned back about the principal
  // point by the roll expected against the reference (the rotation about the optical axis of the
  // last epipolar motion against it; see flow_turn_roll_rate), and that turn composed back into
  // the flow (ComputeFlowField's target_turn): DIS and the variational refinement catch ~35-50 % of a
  // roll on the phantom's round folds (flow_probe, a 2 deg per frame roll), so the roll since
  // the reference was lost in proportion; turned back, the flow measures only what the
  // expectation misses.
  bool flow_turned_by_last_roll = true;
  // ... when that roll is at least this, deg, >= 0: below it the flow's own pull towards no
  // roll is the better prior (at 0.5 deg SimCol3D's true 0.67 deg roll over its 10 frames came
  // out at 1.4 deg; with no floor the phantom's motions without roll lost 0.01-0.05 deg).
  double flow_turn_floor_deg = 1.0;
  // ... that roll carried on by the roll per frame between the last two frames that had one,
  // bounded by flow_turn_max_rate_deg (deg per frame, >= 0), so that one wrong motion does not
  // turn the next flow far: the sets here roll at most 0.5 deg per frame.
  bool flow_turn_roll_rate = true;
  double flow_turn_max_rate_deg = 10.0;
  // The flow computed again within the frame, against the target turned back by the roll that
  // the frame's own epipolar motion found: the flow catches about half of a roll on a smooth
  // wall (the shading of a tube turns with the capsule's light; only the texture moves), so a
  // reference whose roll stays below flow_turn_floor_deg kept about half of it (the held-out
  // small-bowel pass, whose references switch every frame or two: 0.17 of 0.28 deg, 0.30 of
  // 0.65, 0.12 of 0.42). At most flow_refine_passes passes (>= 0; 0 = off), each while the
  // epipolar motion's roll against the reference is at least flow_refine_min_roll_deg (deg,
  // >= 0) and differs from the turn that its flow was computed under by at least
  // flow_refine_min_change_deg (deg, >= 0), and at least flow_refine_min_inlier_fraction of the
  // grid rays agree with it ([0, 1]: a flow that mostly disagrees with one rigid motion, as
  // SimCol3D's frame 6 does at 0.12, is not turned further by its own reading). A pass whose
  // turned flow gives no epipolar motion leaves the frame as it was. Once a pass has been kept,
  // the reference's later frames are turned by the carried roll below flow_turn_floor_deg too.
  int flow_refine_passes = 2;
  double flow_refine_min_roll_deg = 0.5;
  double flow_refine_min_change_deg = 0.2;
  double flow_refine_min_inlier_fraction = 0.25;
  // Where the optical flow gives the rotation but no epipolar motion (too few contour points for
  // the translation's length, or too little parallax for its direction: then the rotation that
  // turns the grid's target rays onto the reference rays), the 3D-3D Omega (Eq. 10-11) poses the
  // frame only if its rotation is within this of the flow's, deg, (0, 180] (180 = always): the
  // flow's rotation rests on hundreds of rays, the 3D-3D one on the brightness depths of the few
  // contour points in common, and a registration of one spurious contour can turn the capsule
  // round. Beyond it the frame has no pose (kRegistrationDisagrees). Where both are sane they
  // differ by < 0.5 deg on the phantom and by up to 4.4 deg on a path-traced narrow tube. Where
  // only the length is missing, the frame keeps the flow's rotation and direction and takes the
  // 3D-3D Omega's length along it (MotionSource::kEpipolarRegistrationLength).
  double max_registration_disagreement_deg = 5.0;
  // Every this many reference contour points is carried by the flow for the translation's
  // length when too few contour points match (>= 1; neighbours are ~1 px apart).
  int epipolar_contour_stride = 3;
  // The translation's length is the median over the reference contour points of brightness
  // distance / unit-baseline triangulated distance, each weighted by parallax^exponent (a
  // triangulation's precision grows with its parallax); [0, 4], 0 = the plain median.
  double scale_parallax_exponent = 1.0;
  // Triangulations with a parallax below this do not enter the translation's length, rad, >= 0.
  double min_triangulation_parallax_rad = 0.01;
  // Largest distance from a flow-displaced reference contour point to its target contour
  // partner, fraction of min(width, height), > 0 (0.0125 = 4 px at 320 x 320).
  double correspondence_distance_fraction = 0.0125;
  // Every this many reference contour points gets a 3D-3D correspondence (>= 1).
  int correspondence_stride = 2;
  // A registered frame with fewer than this fraction of the reference's labels becomes the next
  // reference, [0, 1], if it holds more folds than it shares with the reference and at least
  // min_reference_folds.
  double min_common_label_fraction = 0.2;
  // Fewest fold contours a frame needs to become a new reference (>= 1): a reference of one
  // fold gives the next frames' translation length too few points. The first reference and a
  // relocalisation need only one.
  int min_reference_folds = 2;
  // An epipolar RANSAC that failed against the reference (the warm starts had failed too) runs
  // against it again only this many frames later, frames, >= 1 (1 = on every frame whose warm
  // starts fail): its 60 five-point sets cost ~10 ms at 320 x 320, and on the frames between, the
  // flow from the same reference is no better. The frames between are posed as a failed RANSAC
  // leaves them (the 3D-3D Omega, kept to the flow's rotation where that is known).
  int ransac_retry_frames = 3;
  // After this many frames in a row without a pose (tracking lost, >= 1), the next frame with
  // folds becomes a new reference, posed where the last posed frame was (kRelocalised).
  int relocalise_after_lost_frames = 2;
  // A pose's confidence (FrameResult::pose_confidence) is the fraction of the epipolar grid's
  // usable rays that are inliers of it times 1 / (1 + sigma^2 / this^2), sigma^2 the sum of the
  // squared marginal sigmas of its rotation and translation direction (deg^2,
  // EpipolarPoseUncertainty), deg, > 0: the sigma at which the second factor is one half.
  double pose_confidence_sigma_deg = 0.5;
  // The travel distance's step (TravelMeter::min_step, tremor below it adds nothing): this
  // fraction of the median distance of the first reference's fold points, (0, 1] (0.02: ~1 mm in
  // a colon whose folds are seen ~50 mm away).
  double travel_step_fraction = 0.02;
  // The pose prior's window (PoseSmoother), frames, >= 1 (1 = each frame's own Omega); it
  // restarts at each new reference.
  int pose_smoothing_frames = 12;
  // Seed of the session's random number generator (the 3D-3D RANSAC).
  uint64_t seed = 1;
  absl::Status Validate() const;
};

absl::StatusOr<BamOptions> BamOptionsFrom(const PipelineOptions& options);

absl::StatusOr<std::unique_ptr<Reconstructor>> MakeBamReconstructor(const Camera& camera,
                                                                    const LightCalibration& light,
                                                                    const BamOptions& options);

}  // namespace haustra
