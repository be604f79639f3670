// The `bam` pipeline (Xu et al., "brightness and motion"): per frame the single-frame stages
// (lumen, contours, back-projection, brightness depth), then against the session's reference
// frame the optical flow (Eq. 8-9), the label registry, the rigid motion Omega = ref_from_frame
// (by default from the flow's epipolar geometry, its length from the brightness depth; Eq. 10-11's
// 3D-3D registration as the start and the fallback), the best Omega (Eq. 12) and the registered
// model (Eq. 13 read as fusion: every observation of a label mapped into the world frame with its
// frame's pose, combined per azimuth around the lumen axis by a median, so that single-frame
// depth errors average out, each ring then laid on its plane across the lumen).
//
// Long sessions: when fewer than PipelineOptions::min_common_label_fraction of the reference's
// labels are found in a registered frame, that frame becomes the next reference; poses chain into
// the world frame (the first reference camera) and labels persist across the switch. A frame
// that shares no label with the reference is kTrackingLost (no pose); the reference stays.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/geometry.h"
#include "core/common/light.h"
#include "core/pipeline/flow.h"
#include "core/pipeline/motion.h"
#include "core/pipeline/reconstructor.h"
#include "core/pipeline/tracks.h"
#include "core/pipeline/registry.h"
#include "core/pipeline/single_frame.h"

namespace haustra {

// One frame's view of a fold, in the world frame.
struct FoldObservation {
  int64_t frame_index = 0;
  Points3d points_world_mm;
  Eigen::Vector3d lumen_axis_world = Eigen::Vector3d::UnitZ();  // unit direction
  Eigen::Vector3d camera_centre_world = Eigen::Vector3d::Zero();
  bool closed = false;
};

struct FusionOptions {
  // Azimuth bins around the lumen axis (per bin and observation: the mean of its points; across
  // observations: the component-wise median).
  int azimuth_bins = 90;
  // A fused ring is closed when at least this fraction of the bins is covered and some
  // observation was closed.
  double closed_coverage = 0.9;
  // Bins seen by fewer observations than this fraction of the fold's observations (at least 1)
  // are left out.
  double min_bin_observation_fraction = 0.25;
  // The fused points are then averaged over this many neighbouring bins on each side (covered
  // bins only; wraps around when the ring is closed): a ridge is smooth at this scale.
  int smoothing_half_bins = 2;
  // Planar rings: the fused points are moved along their rays (from the observing cameras'
  // mean centre) onto the plane perpendicular to the lumen axis through their median height. A
  // haustral fold is a ring around the lumen, roughly in the cross-section; the brightness depth
  // errs around a ring (the wall's slant and the light differ from side to side), which made
  // the far rings wavy along the axis (on the phantom an axial spread of 6-14 mm against the
  // true rings' 1.4-2.5 mm) and their circumference too long. The rays keep where the ridge is
  // seen; the plane takes the ring's median distance. Eval suite (bam, near_light, m1-m4):
  // circumference error 320 x 320 18.2/14.4/19.2/14.3 -> 4.8/5.5/4.5/5.3 %, 960 x 720
  // 19.0/16.8/20.5/18.7 -> 3.0/3.2/3.6/7.1 %. The shape tests of the model (max_fusion_residual,
  // max_radial_spread) are made on the rings as observed.
  bool planar_rings = true;
  // The model keeps a fold seen in at least max(min_observations, min_observation_fraction x the
  // session's registered frames) frames: a contour seen in a few frames only is more likely an
  // edge of texture or a specular streak than a fold.
  int min_observations = 3;
  // The model keeps a ring that covers at least this fraction of the azimuth bins (a short arc
  // is as often a piece of texture or a doubled edge of a neighbouring fold as a fold).
  double min_coverage = 0.5;
  double min_observation_fraction = 0.2;
  // The model (bam's Model(); not FuseFold itself) keeps a fused ring only when the median
  // distance of its observations' points to the fused ring is at most this fraction of the
  // ring's mean radius about the lumen axis (the residual after fusion): a fold ridge is fixed in
  // the world, so its observations from every pose agree, while an edge of shading or texture
  // moves with the camera and the light and its observations scatter. On the phantom real folds
  // have 0.02-0.08, spurious rings 0.2-0.34. A large value disables the test.
  double max_fusion_residual = 0.15;
  // ... and when the standard deviation of the fused points' distances to the lumen axis (the
  // line through the ring's centroid along the observations' mean lumen direction) is at most
  // this fraction of their mean: a fold runs around the lumen at a roughly constant radius (a
  // rounded triangle, as in the transverse colon, stays below about 0.2), a partial or doubled
  // edge crossing the wall does not. On the phantom real folds have 0.06-0.09, a doubled edge
  // of the nearest fold 0.3-0.36. A large value disables the test.
  double max_radial_spread = 0.25;
  // Doubled rings: two kept rings whose points lie, in the median, within this fraction of the
  // ring's mean radius about its centroid of the other ring are one fold seen twice (a second
  // edge on the fold's flank, or the same fold under two labels): haustral folds stand well
  // over half a lumen radius apart (on the phantom 1.3-1.6 radii; in the colon ~1-3 cm apart at
  // a radius of ~2-3 cm). The weaker ring (open before closed, then fewer observations, then
  // fewer points) is dropped. 0 disables the test.
  double max_duplicate_distance_fraction = 0.4;
  absl::Status Validate() const;
};

// Fuses the observations of one label into a registered fold (points ordered by azimuth).
// as_observed (optional): the same ring without the planar step (FusionOptions::planar_rings),
// from the same binning.
RegisteredFold FuseFold(int label, const std::vector<FoldObservation>& observations,
                        const FusionOptions& options, RegisteredFold* as_observed = nullptr);

// The doubled-ring test of the model (FusionOptions::max_duplicate_distance_fraction): strongest
// first (closed before open, then the least fusion residual, residuals[i] of folds[i]), a ring
// whose points lie, in the median, within max_distance_fraction of a kept ring's mean radius
// of that ring is dropped. 0 keeps every ring. Returns the kept rings ordered by label.
std::vector<RegisteredFold> DropDoubledRings(std::vector<RegisteredFold> folds,
                                             const std::vector<double>& residuals,
                                             double max_distance_fraction);

struct BamOptions {
  FrameStageOptions frame;
  FlowOptions flow;
  RegistryOptions registry;
  MotionOptions motion;
  // The epipolar motion's options: 5 LM iterations per refinement (started from the previous
  // frame's motion it converges in a few).
  EpipolarOptions epipolar = [] {
    EpipolarOptions o;
    o.refine_iterations = 5;
    return o;
  }();
  FusionOptions fusion;
  // Motion from the epipolar geometry of the flow (rotation and translation direction: rays
  // only, so the brightness depth's per-fold errors stay out of the rotation), the length of the
  // translation from the brightness depth of the reference contours; the 3D-3D registration
  // (Eq. 10) is the fallback when the parallax is too small. false = Eq. 10 only. On the eval
  // suite (tests/eval_suite.sh, near_light, m1-m4), with the warm start, the chained flow and
  // DIS at the finer level: rotation error 320 x 320 20.6/25.9/18.9/23.2 -> 6.7/5.7/7.0/12.5 %,
  // 960 x 720 31/125/31/77 -> 12.8/9.3/6.5/4.1 %; translation 13.2/12.1/13.6/12.5 ->
  // 4.7/8.3/5.5/9.5 % and 13.9/19.9/11.9/17.5 -> 8.3/11.0/8.5/9.6 % (later figures: see
  // epipolar_grid_max_off_axis_deg and epipolar_from_contours).
  bool use_epipolar_motion = true;
  // Grid of flow samples for the epipolar geometry: spacing as a fraction of min(width, height).
  double epipolar_grid_fraction = 0.05;
  // Only grid rays (not epipolar_corners' corners) at most this far off the optical axis enter
  // the epipolar geometry; 180 = all.
  // Near the rim of the fisheye image the wall is near and is stretched radially as the capsule
  // approaches it, which DIS's translational patches do not follow: measured against the true
  // flow (tests/bench/flow_probe on sequences with gt/depth; m4 320 x 320, frame 0 -> 49) the
  // outward flow of the outer ring (0.6-0.8 of the image radius) falls 21 px short of ~35 px,
  // the centre's is within 0.4 px. Radial errors lie along the epipolar lines of a forward
  // motion, so the epipolar error hides them, yet the rim's coherent error pulled the epipolar
  // minimum away from the truth: per image ring, cost(true pose) - cost(estimate) was positive
  // only in the outer two rings (e.g. +165 in the rim against -44 inside, m2 960 x 720, second
  // phantom, frame 49). An angle of the rays (not a fraction of the image) because the stretch
  // is a property of the angle off the direction of travel.
  double epipolar_grid_max_off_axis_deg = 50.0;
  // The reference contour points enter the epipolar fit; false = only the grid, and the
  // contour points' inliers under the fitted motion still give the translation's length. The
  // ridges are occlusion edges (the fold in front of the wall behind it), where the smoothed
  // flow mixes the two motions; they are also densest on the near folds, at the rim. With both
  // changes (50 deg, no contour points), measured with bam_tune over the 4 motions, rotation
  // error mean / max %: 320 x 320 on three phantoms (seed 1-3) 13.6 / 21.6 -> 10.6 / 20.5, 960 x
  // 720 on two 18.3 / 37.9 -> 9.9 / 17.3; translation 6.5 / 10.4 -> 5.9 / 8.9 and 10.2 / 16.2 ->
  // 9.6 / 11.4. Without the contour points but with the whole grid the rim dominates (320 x 320
  // rotation 41 % mean); with the contour points and the grid within 55 deg, 14.6 %; 40 deg
  // leaves too few rays (12.9 % mean, 38.9 % max).
  bool epipolar_from_contours = false;
  // Every this many reference contour points are carried by the flow for the translation's
  // length (and, with epipolar_from_contours, the epipolar fit); neighbours on a contour are
  // ~1 px apart, so their flow errors are nearly the same.
  int epipolar_contour_stride = 3;
  // > 0: instead of the grid, up to this many corners of each reference
  // (cv::goodFeaturesToTrack, at least epipolar_grid_fraction x min(width, height) apart).
  // Measured with 300 corners 0.03 apart, rotation error %, near_light: eval suite 320 x 320
  // 6.3/7.6/6.6/12.3 -> 6.1/10.4/3.6/11.6, 960 x 720 8.5/6.6/6.9/3.0 -> 5.5/11.8/7.1/7.9; a
  // second phantom (bam_tune seed=2) 21.6/14.8/15.4/14.1 -> 14.7/14.4/13.9/15.8 and
  // 24.5/37.9/32.9/26.2 -> 22.8/28.4/25.5/16.3; a third (seed=3, 320 x 320)
  // 14.8/19.9/8.5/22.0 -> 19.8/41.7/11.8/35.2. Not better overall: off.
  int epipolar_corners = 0;
  // The epipolar motion starts from the previous frame's epipolar motion against the same
  // reference and from the 3D-3D Omega, each refined by LM (RefineEpipolarFromStarts); the
  // RANSAC (EstimateEpipolarMotion) runs only when neither start gives a motion. false = RANSAC
  // on every frame.
  bool epipolar_warm_start = true;
  // Also start from no rotation and a translation towards the reference's lumen (the capsule
  // travels along the lumen): 0 = never, 1 = when there is no previous motion against this
  // reference (its first target), 2 = every frame. The first target's start decides the valley
  // of the cost that the later frames' warm starts stay in: a start with a rotation traded for
  // a sideways translation (the two look alike over a short baseline) stays wrong. On
  // simcol3d-10 (SimCol3D's renderer, a 92 deg pinhole; not ours) the first target's 3D-3D
  // start gave an 18 deg wrong translation direction and a -1.7 deg pitch, which persisted:
  // rotation error 2.28 -> 0.80 deg (1.02 deg true), translation 12.9 -> 4.0 %, ATE 0.62 ->
  // 0.31 mm with 1 (2: 1.37 deg, 9.4 %, 0.36 mm). On the phantoms (bam_tune, 320 x 320 seeds
  // 1-3, 960 x 720 seeds 1-2) the rotation and translation errors are unchanged with 1: the
  // MSAC cost picks the 3D-3D start's motion there.
  int epipolar_lumen_start = 1;
  // With a previous epipolar motion, also start from the 3D-3D Omega (twice the cost).
  bool epipolar_3d3d_start = false;
  // The previous frame's motion is refined with the wide stage too (EpipolarOptions::
  // start_inlier_factor: inliers gathered at 4 x refine_inlier_rad, then re-selected); false =
  // at refine_inlier_rad only, which needs the Cauchy loss (EpipolarOptions::cauchy_rounds) to
  // stay stable: with the hard threshold alone the inliers the previous motion selects keep it
  // where it is, and one sequence drifted to 250 % rotation error. On the eval suite
  // (near_light, rotation %) wide + hard threshold against no wide + 2 Cauchy rounds: 320 x 320
  // 6.3/7.6/6.6/12.3 vs 6.7/5.7/7.0/12.5, 960 x 720 8.5/6.6/6.9/3.0 vs 12.8/9.3/6.5/4.1; on a
  // second phantom (bam_tune seed=2) 21.6/14.8/15.4/14.1 vs 20.1/18.7/17.0/19.6 and
  // 24.5/37.9/32.9/26.2 vs 27.6/30.2/30.7/24.5: the same within the spread.
  bool epipolar_warm_wide = true;
  // Each frame's flow from the reference starts from the previous frame's flow from the same
  // reference (ComputeFlow's initial_flow) instead of zero: the displacement grows frame by frame
  // while DIS's coarse-to-fine search starts from zero at its coarsest level.
  bool chain_flow = true;
  // The length of the epipolar translation: the median over the reference contour points of
  // brightness distance / unit-baseline triangulated distance, each weighted by its
  // parallax^scale_parallax_exponent (a triangulation's precision grows with its parallax: the
  // near folds, which the camera passes, weigh more than the far ones near the lumen, whose
  // brightness depth is also the least sure). 0 = the plain median. Measured on the
  // phantom's 4 motions at 320 x 320 over two phantoms (bam_tune seed=1,2), translation error
  // mean / max %: plain 9.8 / 16.6 (near_light), 8.3 / 10.6 (paper); exponent 1: 6.9 / 9.8 and
  // 7.8 / 9.6; exponent 2: 5.9 / 8.8 and 13.2 / 37 (the paper model's depth at the periphery,
  // which parallax^2 trusts most, is its worst).
  double scale_parallax_exponent = 1.0;
  // The unit-baseline triangulation of that scale: true = on the ray of the target's own fold
  // contour point that the flow-displaced reference point matched (FoldCorrespondences, within
  // correspondence_distance_fraction), false = on the flow-displaced point's ray itself. DIS
  // falls short of the radial stretch near the rim (see epipolar_grid_max_off_axis_deg), where the
  // near fold, which weighs most, lies: a short flow is a small parallax, a long triangulated
  // distance and a short translation. The target's contour is detected in the target image, so
  // the matched ray carries the true radial displacement. Measured (bam_tune, the 4 motions,
  // translation error mean / max %): near_light 320 x 320 seeds 1-3 5.9 / 8.9 -> 3.6 / 5.5,
  // 960 x 720 seeds 1-2 9.6 / 11.4 -> 3.7 / 6.7; paper 320 x 320 seeds 1-2 6.9 / 7.8 -> 2.9 / 5.7,
  // 960 x 720 seed 1 4.0 / 5.0 -> 1.6 / 2.0. The 3D-3D alternative (the median of q - R p along
  // the direction, both brightness distances) gave 10.2 / 16.7 at 320 x 320. Where fewer than
  // epipolar.min_points contour points match, the flow rays give it (on simcol3d-10 two
  // frames, which would otherwise fall back to the 3D-3D Omega: 17 deg of rotation error).
  bool scale_from_matched_contours = true;
  // Motion from sparse feature tracks (FeatureTracks: corners of the reference carried frame to
  // frame by Lucas-Kanade on the shading-normalised image, each step a small baseline, then
  // re-registered on the reference): the rotation and the direction of the translation from the
  // tracks' epipolar geometry (see track_refine_3d3d / track_ransac), the length of the
  // translation from the brightness depth (the 3D-3D contour correspondences of Eq. 10 under
  // that rotation: robust mean of q - R p along the direction). The 3D-3D Omega alone is the
  // fallback (too few tracks or correspondences). Overrides use_epipolar_motion. Measured (against the 3D-3D Omega, before the epipolar motion became the default) on the
  // phantom suite (tests/eval_suite.sh, near_light, m1-m4, rotation error %): 320 x 320
  // 20.6/25.9/18.9/23.2 -> 23.3/25.9/14.5/23.2, 960 x 720 31.1/125/30.7/76.8 ->
  // 17.8/125/6.7/76.8; translation and depth about the same. Cost per frame over a 50-frame
  // session (the pipeline's own timers, one thread): ~+3 ms at 320 x 320 (7.3 -> 10.4 ms, over
  // the 10 ms budget) and ~+11 ms at 960 x 720 (17 -> 28 ms); pipeline_bench's 12-frame sessions
  // show +6 / +18 ms, since they pay the reference's feature detection more often. Off until
  // it is cheaper and its gain holds on every motion. With triangulate_depth and
  // motion.refine_on_rays also on, the 320 x 320 rotation errors drop to 10/20/6/17 % but the
  // 960 x 720 ones rise on m1/m4: the next lead.
  bool use_track_motion = false;
  TrackOptions tracks;
  // The tracks' epipolar geometry on unit rays: the LM refinement (refine_iterations,
  // refine_inlier_rad) and, with track_ransac, the RANSAC (ransac_max_iterations).
  EpipolarOptions track_epipolar = [] {
    EpipolarOptions o;
    o.refine_iterations = 10;
    o.ransac_max_iterations = 25;
    return o;
  }();
  // true: the translation along the tracks' epipolar direction (only its length from the
  // brightness depth); false: the whole translation from the brightness depth under the tracks'
  // rotation.
  bool track_translation_direction = true;
  // Candidate models of the tracks: the 3D-3D Omega refined on the tracks' angular epipolar
  // error (RefineEpipolarMotion; cheap, ~1 ms), and the tracks' own RANSAC model
  // (EstimateEpipolarMotion; ~7 ms more at 320 x 320 for 25 iterations: better at 960 x 720 on
  // m2 / m4, 15 / 28 % instead of 62 / 91 %, mixed at 320 x 320). The candidate with the least
  // MSAC cost of the tracks' epipolar errors (threshold track_epipolar.refine_inlier_rad) wins.
  bool track_refine_3d3d = true;
  bool track_ransac = false;
  // Depth optimisation from motion (Sec. 3): each reference contour point's distance is also
  // triangulated from every registered target (flow rays, estimated pose); the registered model
  // of a reference's fold uses the parallax-weighted median of these distances where their
  // total weight (sum of parallax^2, rad^2) reaches this, else the brightness distance.
  bool triangulate_depth = false;
  double min_triangulation_weight = 2e-4;
  // Triangulations with a parallax below this (radians) are not used.
  double min_triangulation_parallax_rad = 0.01;
  // Smoothing of the triangulated distances along the contour (as DepthOptions).
  double triangulation_smoothing_fraction = 0.06;
  // Flow correspondence: largest distance from a flow-displaced reference point to the target
  // contour, fraction of min(width, height) (0.0125 = 4 px at 320 x 320).
  double correspondence_distance_fraction = 0.0125;
  // Every this many reference contour points get a 3D-3D correspondence (Eq. 10; neighbours
  // are ~1 px apart).
  int correspondence_stride = 2;
  // The flow of a ridge point is read this far outwards on the fold's flank, fraction of
  // min(width, height) (0 = on the ridge: measured better on the phantom); see CorrespondenceOptions.
  double flow_offset_fraction = 0.0;
  double min_common_label_fraction = 0.2;
  // Motion prior: the pose of a frame is the value at its timestamp of a straight-line fit (least
  // squares, rotation vector and translation against time) over the Omegas of the last this many
  // registered frames of the same reference, its own included: per-frame registration noise
  // averages out over a locally smooth motion. 1 = the frame's own Omega (no prior). A longer
  // window lags a motion that changes speed, a shorter one passes more per-frame noise; the
  // window restarts at each new reference. Measured with 8 / 12 / 16 frames: the long phantom
  // (haustra synth --motion long --frames 120 --distance-mm 40: a turnaround and a 1.5 deg
  // tremor, the only accelerating sequence with poses we have) ATE 3.59 / 3.06 / 2.85 mm, RPE
  // 0.86 / 0.66 / 0.59 mm and 0.89 / 0.72 / 0.66 deg per frame, travel 30 / 21 / 19 %: at 5
  // fps the noise outweighs the lag. simcol3d-10 (another renderer's motion) is the same with
  // 8, 12 or 16. bam_tune rotation error mean / max %: 320 x 320 seeds 1-3 10.6 / 20.5,
  // 10.6 / 21.1, 10.5 / 21.7; 960 x 720 seeds 1-2 9.9 / 17.3, 9.7 / 17.8, 9.7 / 17.0. 12, the
  // shorter of the two that gain, since a real capsule's bursts may be sharper than the tremor.
  int pose_smoothing_frames = 12;
  // A registered frame also becomes the next reference when the median flow of the reference's
  // contour points exceeds this fraction of min(width, height): large displacements are where
  // the flow is least reliable, so poses chain over moderate steps instead.
  double max_reference_flow_fraction = 1.0;
  // A registered frame also becomes the next reference when the epipolar motion, which had
  // registered frames against the current reference, fails for another reason than too little
  // parallax (the flow from a reference left far behind has too few inliers, or too few contour
  // points match for the translation's length): the frame keeps its 3D-3D Omega and the next
  // frames are registered against it. Measured on a phantom that goes 40 mm forward and back
  // with a 60 deg roll (haustra synth --motion long --frames 120 --distance-mm 40, 320 x 320):
  // without it every frame from the 18th fell back to the 3D-3D Omega, ATE 13.4 -> 2.3 mm, RPE
  // 5.25 mm / 6.2 deg -> 0.91 mm / 1.0 deg per frame, travel distance 413 -> 36 % (with the
  // epipolar motion's cheirality, EstimateEpipolarMotion: the backward half had been lost too).
  // Every 50-frame phantom sequence of bam_tune (320 x 320 seeds 1-3, 960 x 720 seeds 1-2) is
  // unchanged: none loses its epipolar motion.
  bool new_reference_when_tracking_lost = true;
  uint64_t seed = 1;
  absl::Status Validate() const;
};

absl::StatusOr<BamOptions> BamOptionsFrom(const PipelineOptions& options);

absl::StatusOr<std::unique_ptr<Reconstructor>> MakeBamReconstructor(const Camera& camera,
                                                                    const LightCalibration& light,
                                                                    const BamOptions& options);

}  // namespace haustra
