// Scoring of a reconstruction against a sequence's ground truth, exactly as
// ../shared/docs/evaluation.md defines it, so that an outside checker scoring the same files
// agrees with our report:
//   - folds (Xu et al., Tables I and III): visibility, ray-angle matching, the 0# scale, depth
//     and circumference errors, MAD, failures counted;
//   - motion (Table II): ref_from_last translation and rotation, absolute and %;
//   - trajectory: ATE after Sim(3) (and SE(3)) Umeyama alignment, RPE over a frame gap,
//     travel distance;
//   - dense depth: AbsRel, RMSE and delta < 1.25 after per-frame median scaling;
//   - front end and coverage (any set): lumen found (and right, against gt/lumen.csv), posed,
//     fold recall and precision, end point error in % of the path, frame times.
// Every report says which alignment and which scale source it used.
//
// Conventions: all lengths are mm, angles in the report are degrees. A reconstruction's
// trajectory is world_from_frame with world = its first reference camera; its folds are in that
// same world frame. Frames are matched to the ground truth by timestamp.
//
// The ground truth is a value (GroundTruth): from a sequence folder (GroundTruthOf), or filled
// in memory by whoever holds it (e.g. the phantom renderer's poses and rings). The text and
// JSON forms of a report are in report.h.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/fold_ring.h"
#include "core/common/geometry.h"
#include "core/eval/frame_records.h"
#include "core/io/sequence.h"

namespace haustra::eval {

// ---- Inputs ------------------------------------------------------------------------------

// What a reconstruction is scored against. Only frame_timestamps_s is required; each missing
// part leaves its section of the report unavailable.
struct GroundTruth {
  std::string name;    // the report's sequence name
  std::string source;  // where the truth came from (a folder, "phantom"), for error messages
  Camera camera;       // visibility of the rings; its valid mask for dense depth
  std::vector<double> frame_timestamps_s;  // one per frame, increasing (s)
  // world_from_cam of every frame (mm), one per frame; the folds are in the same world.
  std::optional<std::vector<Eigen::Isometry3d>> world_from_cam;
  std::optional<io::FoldSet> folds;
  // Where the lumen lies (gt/lumen.csv), rows with frame indices; frames without a row have
  // no lumen truth.
  std::optional<std::vector<io::LumenTruth>> lumen;
  // The ray-distance map of a frame (CV_32F mm, 0 = unknown); NotFound when that frame has
  // none. Empty function = no dense depth truth.
  std::function<absl::StatusOr<cv::Mat>(int frame)> depth_mm;
};

// The ground truth of a sequence folder: its frames' timestamps, gt/poses.txt, gt/folds.json,
// gt/lumen.csv and gt/depth read on demand (io::ReadGtDepth on a copy of seq's metadata).
GroundTruth GroundTruthOf(const io::Sequence& seq);

// One estimated dense depth map: ray distance from the camera centre (as gt/depth stores it),
// CV_32F, any unit (median scaling removes it); <= 0 or NaN = no estimate.
struct DepthEstimate {
  double timestamp_s = 0.0;
  cv::Mat depth;
};

struct Reconstruction {
  std::vector<io::PoseStamped> trajectory;  // world_from_frame, world = first reference camera
  io::FoldSet folds;                        // registered rings in that world frame
  // True when the reconstruction claims metric scale (calibrated light): every matched fold is
  // then scored with s = 1. False: the scale comes from fold 0# (or Sim(3), see MotionMetrics).
  bool metric_scale = false;
  std::vector<DepthEstimate> depth;  // optional dense depth maps
  // What the session reported per frame (frames.jsonl); empty = unknown, which leaves the
  // lumen, posed and frame-time figures unavailable.
  std::vector<FrameRecord> frames;
};

// Reads a reconstruction from its files: trajectory.tum (TUM, world_from_frame) and, when
// folds_json is not empty, folds.json; when frames_jsonl is not empty, frames.jsonl
// (ReadFramesJsonl). metric_scale is taken from folds.json's "scale" key ("metric" = true);
// without folds.json it is false.
absl::StatusOr<Reconstruction> ReadReconstruction(const std::string& trajectory_tum,
                                                  const std::string& folds_json = "",
                                                  const std::string& frames_jsonl = "");

// ---- Options -----------------------------------------------------------------------------

struct EvalOptions {
  // A trajectory line belongs to a frame when |t_line - t_frame| <= this (seconds).
  double timestamp_tolerance_s = 1e-4;
  // A GT ring is visible when at least this fraction of its points is in front of the
  // reference camera and projects inside its image, field of view and mask.
  double visible_min_fraction = 0.8;
  // Matching: a reconstructed ring matches the nearest GT ring within this mean ray angle.
  double match_max_angle_deg = 4.0;
  // Rings with fewer points than this are not matched.
  int min_ring_points = 8;
  // Number of equal azimuths (around the GT ring's mean ray) at which the rings are paired.
  int match_azimuths = 72;
  // At least this many azimuths must hold a ray of both rings for an angle to be defined
  // (matters for open, partial rings).
  int min_paired_azimuths = 8;
  // A closed reconstructed ring lines up with a GT ring only when it has a ray at no fewer than
  // this fraction of the azimuths where the GT ring has one: a closed ring around the same mean
  // ray crosses every azimuth. Without it, a large ring passing beside a small, distant GT ring
  // (a far fold seen off-centre where the tube bends) paired on the few azimuths facing it, at
  // a small mean angle, and took that GT ring's match. 0 = no test.
  double min_closed_paired_fraction = 0.75;
  // Arc-length samples for ring centroids and mean rays.
  int centroid_samples = 256;
  // The % motion errors are reported only when the true ref_from_last translation is at
  // least this (mm) and the true rotation at least this (degrees).
  double min_translation_for_pct_mm = 1.0;
  double min_rotation_for_pct_deg = 0.5;
  // RPE frame gap (in frame indices; both frames need a trajectory line).
  int rpe_gap_frames = 1;
  // Dense depth: pixels with gt above this are not scored, and scaled estimates are clipped
  // to it. <= 0 = no cap.
  double depth_cap_mm = 100.0;
  // Front end: a found lumen is right when its centre lies within this fraction of the image's
  // shorter side of the gt/lumen.csv point, in (0, 1].
  double lumen_right_fraction = 0.10;
  // Fold recall counts the visible GT folds whose depth (ring centroid z in the reference
  // camera) is at most this (mm).
  double recall_max_depth_mm = 150.0;
  // The truth's distance from the start along the way in: TravelMeter over the true positions
  // with this step (mm, > 0).
  double travel_truth_step_mm = 0.5;

  absl::Status Validate() const;
};

// ---- Reusable pieces ---------------------------------------------------------------------

// Fraction of the ring's points that lie in front of the camera (z > 0) and that the camera
// sees (Camera::Sees: image bounds, field of view, mask). 0 for an empty ring.
double VisibleFraction(const Camera& camera, const Points3d& ring_in_cam);
bool IsRingVisible(const Camera& camera, const Points3d& ring_in_cam, double min_fraction = 0.8);

// Fold depth: z of the ring's centroid over its uniform arc-length resampling.
double FoldDepthMm(const Points3d& ring_in_cam, bool closed, int samples = 256);
// Fold circumference: the length of the closed polyline.
double FoldCircumferenceMm(const Points3d& ring);

// True when a ring can take part in matching: at least min_points points and its arc-length
// centroid in front of the camera (z > 0).
bool IsMatchable(const Points3d& ring_in_cam, bool closed, const EvalOptions& options);

// Mean angle (degrees) between a GT ring and a reconstructed ring seen from the camera at the
// origin: both rings as unit rays, each intersected at options.match_azimuths equal azimuths
// around the GT ring's mean ray (mean of its arc-length-resampled unit rays; a ring crossing an
// azimuth more than once gives the crossing nearest that mean ray), and the angle between the
// two rays averaged over the azimuths where both have one. nullopt when fewer than
// options.min_paired_azimuths azimuths pair up, or, for a closed reconstructed ring, fewer than
// options.min_closed_paired_fraction of the GT ring's azimuths. Scale-free: it depends only on
// the rays.
std::optional<double> RingAngleDeg(const Points3d& gt_in_cam, bool gt_closed,
                                   const Points3d& rec_in_cam, bool rec_closed,
                                   const EvalOptions& options);

struct RingMatch {
  int gt = -1;   // index into the GT ring list
  int rec = -1;  // index into the reconstructed ring list
  double angle_deg = 0.0;
};
// Both ring lists seen from the camera: their points_world_mm are in that camera's
// coordinates (RingsInCamera). Each reconstructed ring picks the nearest matchable GT ring
// within match_max_angle_deg; a GT ring picked by several keeps the nearest. Result sorted by
// GT index.
std::vector<RingMatch> MatchRings(const std::vector<FoldRing>& gt, const std::vector<FoldRing>& rec,
                                  const EvalOptions& options);
// The rings with their points moved into a camera's coordinates (cam_from_world * p).
std::vector<FoldRing> RingsInCamera(const std::vector<FoldRing>& rings,
                                    const Eigen::Isometry3d& cam_from_world);

struct AteResult {
  int n = 0;
  double rmse_mm = 0.0;
  double scale = 1.0;  // of the alignment (1 for SE(3))
  Eigen::Matrix4d gt_from_est = Eigen::Matrix4d::Identity();
};
// Umeyama alignment est -> gt (Eigen::umeyama), with_scale = Sim(3), else SE(3); RMSE of the
// aligned positions. Needs >= 3 pairs of equal count.
absl::StatusOr<AteResult> ComputeAte(const Points3d& est, const Points3d& gt, bool with_scale);

// Sum of the steps between consecutive positions.
double PathLength(const Points3d& positions);

struct DepthFrameErrors {
  int valid_px = 0;
  double median_scale = 1.0;  // median(gt) / median(est) over the valid pixels
  double abs_rel = 0.0;       // mean |s e - g| / g
  double rmse_mm = 0.0;       // sqrt(mean (s e - g)^2)
  double delta_1_25 = 0.0;    // fraction with max(s e / g, g / s e) < 1.25
};
// One frame. Valid pixels: gt > 0 (and <= cap_mm when cap_mm > 0), valid_mask nonzero (when
// not empty), estimate finite and > 0. Scaled estimates are clipped to cap_mm. The median of
// an even count is the mean of the two middle values. Error when no pixel is valid.
absl::StatusOr<DepthFrameErrors> EvaluateDepthFrame(const cv::Mat& est, const cv::Mat& gt_mm,
                                                    const cv::Mat& valid_mask, double cap_mm);

// ---- Report ------------------------------------------------------------------------------

struct FoldRow {
  int gt_id = -1;
  std::optional<int> rec_id;     // set when matched
  bool visible = false;          // from the reference camera
  bool matchable = false;        // >= min points and in front of the reference camera
  bool scale_reference = false;  // the 0# fold (used for the scale, not scored)
  bool scored = false;           // counted in the means
  double match_angle_deg = 0.0;
  // How far apart the reference image holds this GT ring from the others: the median over its
  // points (projected into the reference image) of the distance to the nearest projected point
  // of another GT ring, px; unset when no other GT ring projects. A few px or less, and no
  // detector can tell the two folds apart in that image (beyond evaluation.md: a diagnostic).
  std::optional<double> image_separation_px;
  double depth_gt_mm = 0.0;
  double depth_rec_mm = 0.0;  // after scaling by s
  double depth_abs_diff_mm = 0.0;
  double depth_error_pct = 0.0;
  // Circumference, when both rings are closed.
  bool circumference_scored = false;
  double circumference_gt_mm = 0.0;
  double circumference_rec_mm = 0.0;  // after scaling by s
  double circumference_abs_diff_mm = 0.0;
  double circumference_error_pct = 0.0;
};

struct FoldMetrics {
  bool available = false;  // the truth has fold rings and poses
  int gt_folds = 0;
  int visible = 0;  // GT folds visible from the reference camera
  int matched = 0;  // GT folds with a matched ring (visible or not)
  int matched_visible = 0;
  int failures = 0;  // visible GT folds with no matched ring
  int rec_rings = 0;
  int rec_unmatched = 0;     // reconstructed rings that matched no GT ring
  double scale = 1.0;        // s applied to reconstructed lengths
  std::string scale_source;  // "metric", "fold 0# (gt id N)" or "none"
  int scored_depth = 0;
  int scored_circumference = 0;
  // Means over the scored folds (0 when none is scored; see the counts).
  double depth_error_pct_mean = 0.0;
  double depth_mad_mm = 0.0;
  double circumference_error_pct_mean = 0.0;
  double circumference_mad_mm = 0.0;
  std::vector<FoldRow> rows;  // every GT fold, in GT order
};

struct MotionMetrics {
  bool available = false;
  int ref_index = -1;  // frame indices in the sequence
  int last_index = -1;
  double scale = 1.0;
  std::string scale_source;  // "metric", "fold 0#", "sim3" or "none"
  Eigen::Vector3d t_gt_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d t_est_mm = Eigen::Vector3d::Zero();  // after scaling
  Eigen::Vector3d r_gt_deg = Eigen::Vector3d::Zero();  // rotation vector, reference axes
  Eigen::Vector3d r_est_deg = Eigen::Vector3d::Zero();
  double translation_gt_mm = 0.0;            // ||t_gt||
  double rotation_gt_deg = 0.0;              // ||r_gt||
  double translation_error_mm = 0.0;         // ||s t_est - t_gt||
  double rotation_error_deg = 0.0;           // ||r_est - r_gt||
  double rotation_geodesic_error_deg = 0.0;  // angle of R_gt^T R_est
  std::optional<double> translation_error_pct;
  std::optional<double> rotation_error_pct;
};

struct TrajectoryMetrics {
  int frames = 0;
  int frames_reconstructed = 0;  // frames with a trajectory line
  int unmatched_lines = 0;       // trajectory lines that match no frame
  int ref_index = -1;            // reference frame: the first frame with a line
  int last_index = -1;           // the last frame with a line
  bool has_gt = false;           // the truth has poses (a sequence: gt/poses.txt)
  std::optional<AteResult> ate_sim3;
  std::optional<AteResult> ate_se3;         // when the reconstruction is metric
  std::optional<AteResult> ate_se3_scaled;  // SE(3) after the fold scale, when from folds
  int rpe_gap_frames = 1;
  int rpe_pairs = 0;
  double rpe_scale = 1.0;
  std::string rpe_scale_source;
  double rpe_translation_rmse_mm = 0.0;
  double rpe_rotation_rmse_deg = 0.0;
  bool travel_available = false;
  double travel_scale = 1.0;
  std::string travel_scale_source;
  double travel_gt_mm = 0.0;
  double travel_est_mm = 0.0;  // after scaling
  double travel_error_mm = 0.0;
  double travel_error_pct = 0.0;
  // End point: the last lined frame's position error, ||s t_est - t_gt|| of ref_from_last (the
  // travel scale s), in mm and in % of travel_gt_mm; set with the travel distance (the % also
  // needs travel_gt_mm > 0).
  std::optional<double> end_point_error_mm;
  std::optional<double> end_point_error_pct;
  // What the session reported at the last lined frame (frames.jsonl travel_distance_mm and
  // distance_from_start_mm, times the travel scale s), with the travel distance: the reported
  // travel against travel_gt_mm, and the reported distance from the start against the truth's
  // (TravelMeter, core/common/travel.h, over the true positions with a step of
  // travel_truth_step_mm); both errors in % of travel_gt_mm. Unset without a record there.
  std::optional<double> reported_travel_mm;
  std::optional<double> reported_travel_error_pct;
  std::optional<double> reported_from_start_mm;
  std::optional<double> from_start_gt_mm;
  std::optional<double> reported_from_start_error_pct;
};

struct DepthMetrics {
  bool available = false;
  int estimates = 0;           // depth maps in the reconstruction
  int frames_scored = 0;       // estimates matched to a frame that has GT depth
  int estimates_unscored = 0;  // no frame at that timestamp, no GT depth, or no valid pixel
  double cap_mm = 0.0;
  // Means of the per-frame values.
  double abs_rel = 0.0;
  double rmse_mm = 0.0;
  double delta_1_25 = 0.0;
};

// Front end and coverage (evaluation.md, "for sets from any source"). Lumen and pose fractions
// are over the sequence's frames; a frame without a record (FrameRecord matched by timestamp)
// counts as not found and not posed. A % is nullopt when its count of cases is 0.
struct FrontEndMetrics {
  bool available = false;   // the reconstruction has per-frame records
  int frames = 0;           // frames of the sequence
  int frames_recorded = 0;  // frames with a record
  int lumen_found = 0;
  std::optional<double> lumen_found_pct;
  // Against gt/lumen.csv, over the frames whose row has in_view = 1: right = found within
  // lumen_right_radius_px of the truth; the centre error over those where it was found.
  bool lumen_truth_available = false;
  double lumen_right_radius_px = 0.0;  // lumen_right_fraction * the image's shorter side
  int lumen_truth_frames = 0;          // frames with in_view = 1
  int lumen_right = 0;
  std::optional<double> lumen_right_pct;
  int lumen_centre_scored = 0;  // frames with in_view = 1 and a found lumen
  std::optional<double> lumen_centre_error_median_px;
  std::optional<double> lumen_centre_error_p90_px;  // Quantile 0.9 (core/common/statistics.h)
  int posed = 0;  // frames with has_pose
  std::optional<double> posed_pct;
  // Folds, on sets with GT folds and poses (else nullopt): recall = matched / the visible GT
  // folds at depth <= recall_max_depth_mm; precision = matched reconstructed rings / the
  // reconstructed rings of at least min_ring_points points.
  double recall_max_depth_mm = 150.0;
  int fold_recall_gt = 0;
  int fold_recall_matched = 0;
  std::optional<double> fold_recall_pct;
  int fold_precision_rings = 0;
  int fold_precision_matched = 0;
  std::optional<double> fold_precision_pct;
  // The pipeline's per-frame total (stage "total": decode excluded) over the frames that have
  // it.
  int frames_timed = 0;
  std::optional<double> frame_time_median_ms;
  std::optional<double> frame_time_max_ms;
};

// Whether the reported pose confidence (frames.jsonl "pose_confidence") ranks the poses' errors.
// Each posed frame that is not its own reference (reference_index != index), whose record has a
// ref_from_frame and whose reference is a recorded frame (found by its "index"), is scored
// against the truth's ref_from_frame = inverse(world_from_cam[reference]) world_from_cam[frame]:
// the rotation error is the angle of R_gt^T R_est (deg), the direction error the angle between
// the estimated and true translations (deg; scale-free; only where the true translation is at
// least min_translation_for_pct_mm). Spearman's rho of the confidence against each error:
// negative when higher confidence goes with smaller errors (-1: the confidence orders the errors
// exactly). nullopt with fewer than 3 frames or a constant side.
struct PoseConfidenceMetrics {
  bool available = false;  // the truth has poses and the reconstruction per-frame records
  int frames_scored = 0;
  std::optional<double> rho_rotation;
  int direction_scored = 0;
  std::optional<double> rho_direction;
  std::optional<double> confidence_median;
  // The median rotation error of the frames at or above the median confidence, and below it.
  std::optional<double> rotation_error_median_confident_deg;
  std::optional<double> rotation_error_median_doubtful_deg;
};

// How the scale of the reconstruction's motion changes from one reference to the next (a
// relative-scale session gets a scale per reference unless it ties them). The frames scored for
// the pose confidence (above) whose true translation is at least min_translation_for_pct_mm form
// one segment per reference; a segment's scale is the least-squares
// s = sum t_gt . t_est / sum |t_est|^2 of its ref_from_frame translations, and each switch
// between two consecutive segments (in frame order) drifts by s_next / s_previous - 1.
struct ReferenceScaleSegment {
  int64_t reference_index = 0;  // the client's index of the reference
  int frames = 0;
  double scale = 1.0;
};
struct ReferenceScaleMetrics {
  bool available = false;  // as for PoseConfidenceMetrics
  std::vector<ReferenceScaleSegment> segments;
  int switches_scored = 0;  // segments.size() - 1 when there are any
  std::optional<double> drift_median_pct;  // median |s_next / s_previous - 1|, %
  std::optional<double> drift_max_pct;
  std::optional<double> last_to_first_ratio;  // s_last / s_first
};

// The session's model over a whole pass (forward and back through the same folds): does it hold
// every fold the capsule came near, each once? A GT fold is seen when it is visible (as for
// the fold table) and at most recall_max_depth_mm deep from some posed frame's true camera.
// Each model ring with a known first frame is matched (MatchRings: ray angles, no scale) in
// that frame's camera, the estimated ring in the estimated camera and the GT rings in the true
// one, so the trajectory's drift elsewhere does not matter.
struct ModelPassMetrics {
  bool available = false;  // GT poses and folds
  int gt_seen = 0;         // GT folds seen from some posed frame
  int held_once = 0;       // of those, matched by exactly one model ring
  int held_more = 0;       // ... by two or more (a fold doubled)
  int not_held = 0;        // ... by none
  int rings = 0;           // model rings scored (first frame known and posed)
  int rings_unmatched = 0;  // of those, matching no GT fold at their first frame
  int rings_not_scored = 0;  // first frame unknown or without a pose
  // Per model ring (in the model's order): its label, first frame and the GT fold it matched
  // (its id), if it was scored and matched one.
  struct Ring {
    int label = -1;
    int64_t first_frame = -1;
    std::optional<int> gt_id;
  };
  std::vector<Ring> ring_matches;
  // Per GT fold seen: its id and the labels of the model rings that matched it.
  struct Fold {
    int gt_id = -1;
    std::vector<int> held_by;
  };
  std::vector<Fold> seen_folds;
};

struct EvalReport {
  std::string sequence;
  EvalOptions options;
  TrajectoryMetrics trajectory;
  FoldMetrics folds;
  MotionMetrics motion;
  DepthMetrics depth;
  FrontEndMetrics front_end;
  PoseConfidenceMetrics pose_confidence;
  ReferenceScaleMetrics reference_scale;
  ModelPassMetrics model_pass;
};

// Scores a reconstruction against the truth: the named steps of evaluation.md in order (frame
// matching, folds, ATE, motion, RPE, travel, dense depth, front end), then the pose confidence
// and the scale per reference. Errors (InvalidArgument /
// FailedPrecondition) for bad options, an empty trajectory without per-frame records, a pose
// count other than the frame count, or a trajectory that matches none of the frames. An empty
// trajectory with per-frame records scores the front end alone (no frame was posed). Missing
// ground truth leaves the corresponding section with available = false.
absl::StatusOr<EvalReport> Evaluate(const GroundTruth& truth, const Reconstruction& rec,
                                    const EvalOptions& options = EvalOptions());
// The same against a sequence folder's ground truth (GroundTruthOf(seq)).
absl::StatusOr<EvalReport> Evaluate(const io::Sequence& seq, const Reconstruction& rec,
                                    const EvalOptions& options = EvalOptions());

}  // namespace haustra::eval
