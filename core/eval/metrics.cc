#include "core/eval/metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <string>
#include <utility>

#include <Eigen/Geometry>

#include "absl/strings/str_cat.h"
#include "core/common/statistics.h"
#include "core/common/travel.h"
#include "core/io/folds_json.h"
#include "core/io/sequence_reader.h"
#include "core/io/tum.h"

namespace haustra::eval {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

double AngleBetweenDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * kRadToDeg;
}

// The rays of a ring at equal azimuths around a mean ray (gnomonic projection onto the plane
// perpendicular to the mean ray, where great-circle arcs between rays are straight lines).
class AzimuthSampler {
 public:
  AzimuthSampler(const Eigen::Vector3d& mean_ray, int azimuths) : m_(mean_ray), k_(azimuths) {
    const Eigen::Vector3d a =
        std::abs(m_.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
    e1_ = m_.cross(a).normalized();
    e2_ = m_.cross(e1_);
  }

  std::vector<std::optional<Eigen::Vector3d>> Sample(const Points3d& ring, bool closed) const {
    const int n = static_cast<int>(ring.size());
    std::vector<std::optional<Eigen::Vector2d>> q(n);
    for (int j = 0; j < n; ++j) {
      const double norm = ring[j].norm();
      if (!(norm > 0)) continue;
      const Eigen::Vector3d u = ring[j] / norm;
      const double c = u.dot(m_);
      if (c <= 1e-9) continue;  // at or beyond 90 degrees from the mean ray
      q[j] = Eigen::Vector2d(u.dot(e1_) / c, u.dot(e2_) / c);
    }
    const int segments = closed ? n : n - 1;
    std::vector<std::optional<Eigen::Vector3d>> rays(k_);
    for (int k = 0; k < k_; ++k) {
      const double phi = 2.0 * M_PI * k / k_;
      const Eigen::Vector2d d(std::cos(phi), std::sin(phi));
      double best_lambda = std::numeric_limits<double>::infinity();
      for (int s = 0; s < segments; ++s) {
        const auto& qa = q[s];
        const auto& qb = q[(s + 1) % n];
        if (!qa || !qb) continue;
        const Eigen::Vector2d w = *qb - *qa;
        const double w_cross_d = Cross(w, d);
        if (std::abs(w_cross_d) < 1e-15) continue;
        const double t = Cross(d, *qa) / w_cross_d;
        const double lambda = Cross(*qa, w) / -w_cross_d;
        if (t < 0.0 || t > 1.0 || lambda <= 0.0) continue;
        if (lambda < best_lambda) best_lambda = lambda;
      }
      if (std::isfinite(best_lambda)) {
        rays[k] = (m_ + best_lambda * (d.x() * e1_ + d.y() * e2_)).normalized();
      }
    }
    return rays;
  }

 private:
  static double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return a.x() * b.y() - a.y() * b.x();
  }
  Eigen::Vector3d m_, e1_, e2_;
  int k_;
};

// Timestamp matching of trajectory lines (or depth estimates) to frames.
struct FrameMatch {
  std::vector<int> line_of_frame;  // -1 = no line
  int unmatched_lines = 0;
};

// Each line goes to the nearest frame within tolerance_s; a frame claimed by several lines
// keeps the nearest. frames_s must increase.
FrameMatch MatchTimestamps(const std::vector<double>& frames_s, const std::vector<double>& stamps,
                           double tolerance_s) {
  FrameMatch fm;
  fm.line_of_frame.assign(frames_s.size(), -1);
  std::vector<double> best_dt(frames_s.size(), std::numeric_limits<double>::infinity());
  for (size_t j = 0; j < stamps.size(); ++j) {
    // Frames are in increasing time: binary search for the nearest.
    auto it = std::lower_bound(frames_s.begin(), frames_s.end(), stamps[j]);
    int best = -1;
    double dt = std::numeric_limits<double>::infinity();
    for (auto c : {it, it == frames_s.begin() ? it : it - 1}) {
      if (c == frames_s.end()) continue;
      const double d = std::abs(*c - stamps[j]);
      if (d < dt) {
        dt = d;
        best = static_cast<int>(c - frames_s.begin());
      }
    }
    if (best < 0 || dt > tolerance_s) continue;
    if (dt < best_dt[best]) {
      best_dt[best] = dt;
      fm.line_of_frame[best] = static_cast<int>(j);
    }
  }
  int used = 0;
  for (int l : fm.line_of_frame) used += l >= 0;
  fm.unmatched_lines = static_cast<int>(stamps.size()) - used;
  return fm;
}

// The per-frame records (frames.jsonl) matched to the sequence's frames by timestamp.
FrameMatch MatchRecords(const GroundTruth& truth, const Reconstruction& rec, const EvalOptions& options) {
  std::vector<double> stamps;
  for (const FrameRecord& r : rec.frames) stamps.push_back(r.timestamp_s);
  return MatchTimestamps(truth.frame_timestamps_s, stamps, options.timestamp_tolerance_s);
}

double ScaleRmse(const std::vector<double>& sq) {
  if (sq.empty()) return 0.0;
  double s = 0.0;
  for (double v : sq) s += v;
  return std::sqrt(s / sq.size());
}

}  // namespace

// ---- options -----------------------------------------------------------------------------

absl::Status EvalOptions::Validate() const {
  if (!(timestamp_tolerance_s >= 0.0)) {
    return absl::InvalidArgumentError("EvalOptions.timestamp_tolerance_s must be >= 0");
  }
  if (!(visible_min_fraction > 0.0 && visible_min_fraction <= 1.0)) {
    return absl::InvalidArgumentError("EvalOptions.visible_min_fraction must be in (0, 1]");
  }
  if (!(match_max_angle_deg > 0.0 && match_max_angle_deg < 90.0)) {
    return absl::InvalidArgumentError("EvalOptions.match_max_angle_deg must be in (0, 90)");
  }
  if (min_ring_points < 2)
    return absl::InvalidArgumentError("EvalOptions.min_ring_points must be >= 2");
  if (match_azimuths < 4)
    return absl::InvalidArgumentError("EvalOptions.match_azimuths must be >= 4");
  if (!(min_closed_paired_fraction >= 0.0 && min_closed_paired_fraction <= 1.0))
    return absl::InvalidArgumentError("EvalOptions.min_closed_paired_fraction must be in [0, 1]");
  if (min_paired_azimuths < 1 || min_paired_azimuths > match_azimuths) {
    return absl::InvalidArgumentError(
        "EvalOptions.min_paired_azimuths must be in [1, match_azimuths]");
  }
  if (centroid_samples < 8)
    return absl::InvalidArgumentError("EvalOptions.centroid_samples must be >= 8");
  if (!(min_translation_for_pct_mm >= 0.0) || !(min_rotation_for_pct_deg >= 0.0)) {
    return absl::InvalidArgumentError("EvalOptions: the % thresholds must be >= 0");
  }
  if (rpe_gap_frames < 1)
    return absl::InvalidArgumentError("EvalOptions.rpe_gap_frames must be >= 1");
  if (!std::isfinite(depth_cap_mm))
    return absl::InvalidArgumentError("EvalOptions.depth_cap_mm must be finite");
  if (!(lumen_right_fraction > 0.0 && lumen_right_fraction <= 1.0))
    return absl::InvalidArgumentError("EvalOptions.lumen_right_fraction must be in (0, 1]");
  if (!(recall_max_depth_mm > 0.0))
    return absl::InvalidArgumentError("EvalOptions.recall_max_depth_mm must be > 0");
  if (!(travel_truth_step_mm > 0.0))
    return absl::InvalidArgumentError("EvalOptions.travel_truth_step_mm must be > 0");
  return absl::OkStatus();
}

// ---- reading -----------------------------------------------------------------------------

absl::StatusOr<Reconstruction> ReadReconstruction(const std::string& trajectory_tum,
                                                  const std::string& folds_json,
                                                  const std::string& frames_jsonl) {
  Reconstruction rec;
  absl::StatusOr<std::vector<io::PoseStamped>> traj = io::ReadTum(trajectory_tum);
  if (!traj.ok()) return traj.status();
  rec.trajectory = *std::move(traj);
  if (!folds_json.empty()) {
    absl::StatusOr<io::FoldSet> folds = io::ReadFoldsJson(folds_json);
    if (!folds.ok()) return folds.status();
    rec.folds = *std::move(folds);
    rec.metric_scale = rec.folds.scale == "metric";
  } else {
    rec.folds.scale = "relative";
  }
  if (!frames_jsonl.empty()) {
    absl::StatusOr<std::vector<FrameRecord>> frames = ReadFramesJsonl(frames_jsonl);
    if (!frames.ok()) return frames.status();
    rec.frames = *std::move(frames);
  }
  return rec;
}

// ---- reusable pieces ---------------------------------------------------------------------

double VisibleFraction(const Camera& camera, const Points3d& ring_in_cam) {
  if (ring_in_cam.empty()) return 0.0;
  int seen = 0;
  for (const Eigen::Vector3d& p : ring_in_cam) {
    if (p.z() > 0.0 && camera.Sees(p)) ++seen;
  }
  return static_cast<double>(seen) / ring_in_cam.size();
}

bool IsRingVisible(const Camera& camera, const Points3d& ring_in_cam, double min_fraction) {
  return !ring_in_cam.empty() && VisibleFraction(camera, ring_in_cam) >= min_fraction;
}

double FoldDepthMm(const Points3d& ring_in_cam, bool closed, int samples) {
  return ArcLengthCentroid(ring_in_cam, closed, samples).z();
}

double FoldCircumferenceMm(const Points3d& ring) { return PolylineLength(ring, /*closed=*/true); }

bool IsMatchable(const Points3d& ring_in_cam, bool closed, const EvalOptions& options) {
  if (static_cast<int>(ring_in_cam.size()) < options.min_ring_points) return false;
  return FoldDepthMm(ring_in_cam, closed, options.centroid_samples) > 0.0;
}

std::optional<double> RingAngleDeg(const Points3d& gt_in_cam, bool gt_closed,
                                   const Points3d& rec_in_cam, bool rec_closed,
                                   const EvalOptions& options) {
  if (gt_in_cam.size() < 2 || rec_in_cam.size() < 2) return std::nullopt;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& p :
       ResamplePolyline(gt_in_cam, options.centroid_samples, gt_closed)) {
    if (p.norm() > 0) mean += p.normalized();
  }
  if (!(mean.norm() > 1e-12)) return std::nullopt;
  const AzimuthSampler sampler(mean.normalized(), options.match_azimuths);
  const auto gt_rays = sampler.Sample(gt_in_cam, gt_closed);
  const auto rec_rays = sampler.Sample(rec_in_cam, rec_closed);
  double sum = 0.0;
  int paired = 0, gt_sampled = 0;
  for (int k = 0; k < options.match_azimuths; ++k) {
    if (gt_rays[k]) ++gt_sampled;
    if (!gt_rays[k] || !rec_rays[k]) continue;
    sum += AngleBetweenDeg(*gt_rays[k], *rec_rays[k]);
    ++paired;
  }
  if (paired < options.min_paired_azimuths) return std::nullopt;
  if (rec_closed && paired < options.min_closed_paired_fraction * gt_sampled) return std::nullopt;
  return sum / paired;
}

std::vector<FoldRing> RingsInCamera(const std::vector<FoldRing>& rings,
                                    const Eigen::Isometry3d& cam_from_world) {
  std::vector<FoldRing> out = rings;
  for (FoldRing& ring : out) ring.points_world_mm = Transform(cam_from_world, ring.points_world_mm);
  return out;
}

std::vector<RingMatch> MatchRings(const std::vector<FoldRing>& gt, const std::vector<FoldRing>& rec,
                                  const EvalOptions& options) {
  std::vector<bool> gt_ok(gt.size());
  for (size_t g = 0; g < gt.size(); ++g) {
    gt_ok[g] = IsMatchable(gt[g].points_world_mm, gt[g].closed, options);
  }
  // Per GT ring, the nearest reconstructed ring that chose it.
  std::vector<RingMatch> best(gt.size());
  for (size_t r = 0; r < rec.size(); ++r) {
    if (!IsMatchable(rec[r].points_world_mm, rec[r].closed, options)) continue;
    int choice = -1;
    double choice_angle = options.match_max_angle_deg;
    for (size_t g = 0; g < gt.size(); ++g) {
      if (!gt_ok[g]) continue;
      const std::optional<double> a = RingAngleDeg(gt[g].points_world_mm, gt[g].closed,
                                                   rec[r].points_world_mm, rec[r].closed, options);
      // The nearest; on a tie the first GT ring keeps it.
      if (a && (*a < choice_angle || (choice < 0 && *a <= choice_angle))) {
        choice_angle = *a;
        choice = static_cast<int>(g);
      }
    }
    if (choice < 0) continue;
    RingMatch& b = best[choice];
    if (b.rec < 0 || choice_angle < b.angle_deg)
      b = RingMatch{choice, static_cast<int>(r), choice_angle};
  }
  std::vector<RingMatch> out;
  for (const RingMatch& m : best) {
    if (m.rec >= 0) out.push_back(m);
  }
  return out;
}

absl::StatusOr<AteResult> ComputeAte(const Points3d& est, const Points3d& gt, bool with_scale) {
  if (est.size() != gt.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ATE needs equal counts, got ", est.size(),
                                                   " estimated and ", gt.size(),
                                                   " true positions"));
  }
  if (est.size() < 3) {
    return absl::FailedPreconditionError(
        absl::StrCat("ATE needs at least 3 positions, got ", est.size()));
  }
  const int n = static_cast<int>(est.size());
  Eigen::Matrix3Xd src(3, n), dst(3, n);
  for (int i = 0; i < n; ++i) {
    src.col(i) = est[i];
    dst.col(i) = gt[i];
  }
  const Eigen::Vector3d mean = src.rowwise().mean();
  if ((src.colwise() - mean).norm() < 1e-12) {
    return absl::FailedPreconditionError("ATE: the estimated positions are all equal");
  }
  AteResult r;
  r.n = n;
  r.gt_from_est = Eigen::umeyama(src, dst, with_scale);
  const Eigen::Matrix3d sr = r.gt_from_est.topLeftCorner<3, 3>();
  r.scale = with_scale ? std::cbrt(sr.determinant()) : 1.0;
  double sum = 0.0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d aligned = sr * src.col(i) + r.gt_from_est.topRightCorner<3, 1>();
    sum += (aligned - dst.col(i)).squaredNorm();
  }
  r.rmse_mm = std::sqrt(sum / n);
  if (!std::isfinite(r.rmse_mm) || !std::isfinite(r.scale)) {
    return absl::FailedPreconditionError("ATE: degenerate alignment");
  }
  return r;
}

double PathLength(const Points3d& positions) { return PolylineLength(positions, false); }

absl::StatusOr<DepthFrameErrors> EvaluateDepthFrame(const cv::Mat& est, const cv::Mat& gt_mm,
                                                    const cv::Mat& valid_mask, double cap_mm) {
  if (est.empty() || gt_mm.empty() || est.size() != gt_mm.size()) {
    return absl::InvalidArgumentError(
        "depth: estimate and ground truth must be non-empty maps "
        "of the same size");
  }
  if (est.channels() != 1 || gt_mm.channels() != 1) {
    return absl::InvalidArgumentError("depth: maps must be single-channel");
  }
  if (!valid_mask.empty() && (valid_mask.size() != gt_mm.size() || valid_mask.type() != CV_8UC1)) {
    return absl::InvalidArgumentError("depth: the valid mask must be CV_8UC1 of the maps' size");
  }
  cv::Mat e, g;
  est.convertTo(e, CV_64F);
  gt_mm.convertTo(g, CV_64F);
  std::vector<double> ev, gv;
  for (int v = 0; v < g.rows; ++v) {
    const double* ep = e.ptr<double>(v);
    const double* gp = g.ptr<double>(v);
    const uint8_t* mp = valid_mask.empty() ? nullptr : valid_mask.ptr<uint8_t>(v);
    for (int u = 0; u < g.cols; ++u) {
      if (!(gp[u] > 0.0) || (cap_mm > 0.0 && gp[u] > cap_mm)) continue;
      if (mp && mp[u] == 0) continue;
      if (!std::isfinite(ep[u]) || !(ep[u] > 0.0)) continue;
      ev.push_back(ep[u]);
      gv.push_back(gp[u]);
    }
  }
  if (ev.empty()) return absl::FailedPreconditionError("depth: no valid pixel to score");
  DepthFrameErrors r;
  r.valid_px = static_cast<int>(ev.size());
  r.median_scale = Median(gv) / Median(ev);
  double abs_rel = 0.0, sq = 0.0;
  int inliers = 0;
  for (size_t i = 0; i < ev.size(); ++i) {
    double s = r.median_scale * ev[i];
    if (cap_mm > 0.0) s = std::min(s, cap_mm);
    abs_rel += std::abs(s - gv[i]) / gv[i];
    sq += (s - gv[i]) * (s - gv[i]);
    if (std::max(s / gv[i], gv[i] / s) < 1.25) ++inliers;
  }
  r.abs_rel = abs_rel / ev.size();
  r.rmse_mm = std::sqrt(sq / ev.size());
  r.delta_1_25 = static_cast<double>(inliers) / ev.size();
  return r;
}

// ---- ground truth ------------------------------------------------------------------------

GroundTruth GroundTruthOf(const io::Sequence& seq) {
  GroundTruth truth;
  truth.name = seq.info.name;
  truth.source = seq.dir;
  truth.camera = seq.camera;
  for (const io::FrameEntry& f : seq.frames) truth.frame_timestamps_s.push_back(f.timestamp_s);
  if (seq.gt_poses) {
    truth.world_from_cam.emplace();
    for (const io::PoseStamped& p : *seq.gt_poses)
      truth.world_from_cam->push_back(p.world_from_cam);
  }
  truth.folds = seq.gt_folds;
  truth.lumen = seq.gt_lumen;
  if (seq.has_gt_depth) {
    truth.depth_mm = [seq](int frame) { return io::ReadGtDepth(seq, frame); };
  }
  return truth;
}

// ---- Evaluate: the steps -----------------------------------------------------------------

namespace {

// The reconstruction's lines matched to the truth's frames, and both trajectories seen from the
// reference frame (the first frame with a line).
struct AlignedFrames {
  const GroundTruth* truth = nullptr;
  const Reconstruction* rec = nullptr;
  std::vector<int> line_of_frame;  // per frame: the trajectory line, -1 = none
  std::vector<int> lined;          // frame indices with a line, in order
  int ref = -1, last = -1;
  Eigen::Isometry3d rec_ref_from_world = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d gt_ref_from_world = Eigen::Isometry3d::Identity();  // identity without GT

  bool has_gt() const { return truth->world_from_cam.has_value(); }
  Eigen::Isometry3d EstRefFrom(int i) const {
    return rec_ref_from_world * rec->trajectory[line_of_frame[i]].world_from_cam;
  }
  Eigen::Isometry3d GtRefFrom(int i) const {
    return gt_ref_from_world * (*truth->world_from_cam)[i];
  }
  // Positions of the lined frames, estimated and true.
  Points3d EstPositions() const {
    Points3d out;
    for (int i : lined) out.push_back(EstRefFrom(i).translation());
    return out;
  }
  Points3d GtPositions() const {
    Points3d out;
    for (int i : lined) out.push_back(GtRefFrom(i).translation());
    return out;
  }
};

// The scale applied to the reconstruction's motion, RPE and travel, and where it came from.
struct MotionScale {
  double scale = 1.0;
  std::string source = "none";  // "metric", "fold 0#", "sim3" or "none"
};

absl::Status CheckInputs(const GroundTruth& truth, const Reconstruction& rec,
                         const EvalOptions& options) {
  if (absl::Status st = options.Validate(); !st.ok()) return st;
  if (truth.frame_timestamps_s.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("sequence ", truth.source, " has no frames"));
  }
  if (rec.trajectory.empty() && rec.frames.empty()) {
    return absl::InvalidArgumentError(
        "the reconstruction's trajectory is empty and it has no per-frame records");
  }
  if (truth.world_from_cam && truth.world_from_cam->size() != truth.frame_timestamps_s.size()) {
    return absl::InvalidArgumentError(absl::StrCat("sequence ", truth.source, " has ",
                                                   truth.world_from_cam->size(), " GT poses for ",
                                                   truth.frame_timestamps_s.size(), " frames"));
  }
  return absl::OkStatus();
}

// Frame matching: fills the frame counts of tm; FailedPrecondition when no line matches.
absl::StatusOr<AlignedFrames> AlignFrames(const GroundTruth& truth, const Reconstruction& rec,
                                          const EvalOptions& options, TrajectoryMetrics* tm) {
  AlignedFrames frames;
  frames.truth = &truth;
  frames.rec = &rec;
  std::vector<double> stamps;
  for (const io::PoseStamped& p : rec.trajectory) stamps.push_back(p.timestamp_s);
  const FrameMatch fm =
      MatchTimestamps(truth.frame_timestamps_s, stamps, options.timestamp_tolerance_s);
  frames.line_of_frame = fm.line_of_frame;
  const int n = static_cast<int>(truth.frame_timestamps_s.size());
  tm->frames = n;
  tm->unmatched_lines = fm.unmatched_lines;
  for (int i = 0; i < n; ++i) {
    if (fm.line_of_frame[i] >= 0) frames.lined.push_back(i);
  }
  tm->frames_reconstructed = static_cast<int>(frames.lined.size());
  if (frames.lined.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("no trajectory line matches a frame timestamp of ", truth.source,
                     " (tolerance ", options.timestamp_tolerance_s, " s)"));
  }
  frames.ref = frames.lined.front();
  frames.last = frames.lined.back();
  tm->ref_index = frames.ref;
  tm->last_index = frames.last;
  frames.rec_ref_from_world = rec.trajectory[fm.line_of_frame[frames.ref]].world_from_cam.inverse();
  tm->has_gt = frames.has_gt();
  if (tm->has_gt) frames.gt_ref_from_world = (*truth.world_from_cam)[frames.ref].inverse();
  return frames;
}

// ---- folds ----

// FoldRow::image_separation_px of every ring (points in the reference camera).
std::vector<std::optional<double>> ImageSeparationsPx(const std::vector<FoldRing>& rings, const Camera& camera) {
  std::vector<std::vector<Eigen::Vector2d>> projected(rings.size());
  for (size_t g = 0; g < rings.size(); ++g)
    for (const Eigen::Vector3d& p : rings[g].points_world_mm)
      if (auto px = camera.Project(p)) projected[g].push_back(*px);
  std::vector<std::optional<double>> out(rings.size());
  for (size_t g = 0; g < rings.size(); ++g) {
    std::vector<double> nearest;
    for (const Eigen::Vector2d& a : projected[g]) {
      double best2 = std::numeric_limits<double>::infinity();
      for (size_t h = 0; h < rings.size(); ++h) {
        if (h == g) continue;
        for (const Eigen::Vector2d& b : projected[h]) best2 = std::min(best2, (a - b).squaredNorm());
      }
      if (std::isfinite(best2)) nearest.push_back(std::sqrt(best2));
    }
    if (!nearest.empty()) out[g] = Median(std::move(nearest));
  }
  return out;
}

// One row per GT ring (visibility, depth, circumference, its match); raw_rec_depth /
// raw_rec_circ get the matched rings' unscaled depth and circumference (0 when unmatched).
void FoldRows(const std::vector<FoldRing>& gt_rings, const std::vector<FoldRing>& rec_rings,
              const Camera& camera, const EvalOptions& options, FoldMetrics* fo,
              std::vector<double>* raw_rec_depth, std::vector<double>* raw_rec_circ) {
  const std::vector<RingMatch> matches = MatchRings(gt_rings, rec_rings, options);
  std::vector<std::optional<RingMatch>> match_of_gt(gt_rings.size());
  for (const RingMatch& m : matches) match_of_gt[m.gt] = m;
  fo->rec_unmatched = fo->rec_rings - static_cast<int>(matches.size());
  raw_rec_depth->assign(gt_rings.size(), 0.0);
  raw_rec_circ->assign(gt_rings.size(), 0.0);
  const std::vector<std::optional<double>> separation_px = ImageSeparationsPx(gt_rings, camera);
  for (size_t g = 0; g < gt_rings.size(); ++g) {
    const FoldRing& gt = gt_rings[g];
    FoldRow row;
    row.image_separation_px = separation_px[g];
    row.gt_id = gt.label;
    row.visible = IsRingVisible(camera, gt.points_world_mm, options.visible_min_fraction);
    row.matchable = IsMatchable(gt.points_world_mm, gt.closed, options);
    row.depth_gt_mm = FoldDepthMm(gt.points_world_mm, gt.closed, options.centroid_samples);
    row.circumference_gt_mm = FoldCircumferenceMm(gt.points_world_mm);
    if (match_of_gt[g]) {
      const FoldRing& rec = rec_rings[match_of_gt[g]->rec];
      row.rec_id = rec.label;
      row.match_angle_deg = match_of_gt[g]->angle_deg;
      (*raw_rec_depth)[g] = FoldDepthMm(rec.points_world_mm, rec.closed, options.centroid_samples);
      (*raw_rec_circ)[g] = FoldCircumferenceMm(rec.points_world_mm);
      row.circumference_scored = gt.closed && rec.closed;
      ++fo->matched;
      if (row.visible) ++fo->matched_visible;
    }
    if (row.visible) ++fo->visible;
    if (row.visible && !row.rec_id) ++fo->failures;
    fo->rows.push_back(row);
  }
}

// The scale s: metric (1), else fold 0# = the matched fold with the least GT depth, whose row
// becomes the scale reference; "none" (1) when nothing matched.
void FoldScale(bool metric_scale, const std::vector<double>& raw_rec_depth, FoldMetrics* fo) {
  if (metric_scale) {
    fo->scale = 1.0;
    fo->scale_source = "metric";
    return;
  }
  int zero = -1;
  for (size_t g = 0; g < fo->rows.size(); ++g) {
    if (fo->rows[g].rec_id && (zero < 0 || fo->rows[g].depth_gt_mm < fo->rows[zero].depth_gt_mm)) {
      zero = static_cast<int>(g);
    }
  }
  if (zero < 0) {
    fo->scale = 1.0;
    fo->scale_source = "none";
    return;
  }
  fo->scale = fo->rows[zero].depth_gt_mm / raw_rec_depth[zero];
  fo->scale_source = absl::StrCat("fold 0# (gt id ", fo->rows[zero].gt_id, ")");
  fo->rows[zero].scale_reference = true;
}

// The scaled errors of every matched row, and their means over the scored ones (every matched
// fold but the scale reference; circumference only where both rings are closed).
void FoldErrors(const std::vector<double>& raw_rec_depth, const std::vector<double>& raw_rec_circ,
                FoldMetrics* fo) {
  double depth_pct = 0.0, depth_abs = 0.0, circ_pct = 0.0, circ_abs = 0.0;
  for (size_t g = 0; g < fo->rows.size(); ++g) {
    FoldRow& row = fo->rows[g];
    if (!row.rec_id) continue;
    row.depth_rec_mm = fo->scale * raw_rec_depth[g];
    row.depth_abs_diff_mm = std::abs(row.depth_rec_mm - row.depth_gt_mm);
    row.depth_error_pct = 100.0 * row.depth_abs_diff_mm / std::abs(row.depth_gt_mm);
    row.circumference_rec_mm = fo->scale * raw_rec_circ[g];
    row.circumference_abs_diff_mm = std::abs(row.circumference_rec_mm - row.circumference_gt_mm);
    row.circumference_error_pct =
        row.circumference_gt_mm > 0
            ? 100.0 * row.circumference_abs_diff_mm / row.circumference_gt_mm
            : 0.0;
    if (row.scale_reference) continue;
    row.scored = true;
    ++fo->scored_depth;
    depth_pct += row.depth_error_pct;
    depth_abs += row.depth_abs_diff_mm;
    if (row.circumference_scored) {
      ++fo->scored_circumference;
      circ_pct += row.circumference_error_pct;
      circ_abs += row.circumference_abs_diff_mm;
    }
  }
  if (fo->scored_depth > 0) {
    fo->depth_error_pct_mean = depth_pct / fo->scored_depth;
    fo->depth_mad_mm = depth_abs / fo->scored_depth;
  }
  if (fo->scored_circumference > 0) {
    fo->circumference_error_pct_mean = circ_pct / fo->scored_circumference;
    fo->circumference_mad_mm = circ_abs / fo->scored_circumference;
  }
}

// Folds (Tables I and III): both ring sets moved into the reference camera, matched, scaled
// and scored. Unavailable without GT rings or GT poses.
FoldMetrics ScoreFolds(const AlignedFrames& frames, const EvalOptions& options) {
  FoldMetrics fo;
  const GroundTruth& truth = *frames.truth;
  if (!truth.folds || !frames.has_gt()) return fo;
  fo.available = true;
  const std::vector<FoldRing> gt_rings =
      RingsInCamera(truth.folds->folds, frames.gt_ref_from_world);
  const std::vector<FoldRing> rec_rings =
      RingsInCamera(frames.rec->folds.folds, frames.rec_ref_from_world);
  fo.gt_folds = static_cast<int>(gt_rings.size());
  fo.rec_rings = static_cast<int>(rec_rings.size());
  std::vector<double> raw_rec_depth, raw_rec_circ;
  FoldRows(gt_rings, rec_rings, truth.camera, options, &fo, &raw_rec_depth, &raw_rec_circ);
  FoldScale(frames.rec->metric_scale, raw_rec_depth, &fo);
  FoldErrors(raw_rec_depth, raw_rec_circ, &fo);
  return fo;
}

bool HasFoldScale(const FoldMetrics& fo) {
  return fo.available && fo.scale_source != "none" && fo.scale_source != "metric";
}

// ---- trajectory ----

ModelPassMetrics ScoreModelPass(const AlignedFrames& frames, const EvalOptions& options) {
  ModelPassMetrics mp;
  const GroundTruth& truth = *frames.truth;
  if (!truth.folds || !frames.has_gt()) return mp;
  mp.available = true;
  const std::vector<FoldRing>& gt = truth.folds->folds;
  const std::vector<Eigen::Isometry3d>& gt_world_from_cam = *truth.world_from_cam;
  std::vector<bool> seen(gt.size(), false);
  for (size_t g = 0; g < gt.size(); ++g) {
    for (int i : frames.lined) {
      const Points3d in_cam = Transform(gt_world_from_cam[i].inverse(), gt[g].points_world_mm);
      if (IsRingVisible(truth.camera, in_cam, options.visible_min_fraction) &&
          FoldDepthMm(in_cam, gt[g].closed, options.centroid_samples) <= options.recall_max_depth_mm) {
        seen[g] = true;
        ++mp.gt_seen;
        break;
      }
    }
  }
  std::vector<std::vector<int>> holders(gt.size());
  const int frame_count = static_cast<int>(frames.line_of_frame.size());
  for (const FoldRing& r : frames.rec->folds.folds) {
    const int64_t f = r.first_frame;
    mp.ring_matches.push_back({r.label, f, std::nullopt});
    if (f < 0 || f >= frame_count || frames.line_of_frame[f] < 0) {
      ++mp.rings_not_scored;
      continue;
    }
    ++mp.rings;
    const Eigen::Isometry3d rec_cam_from_world =
        frames.rec->trajectory[frames.line_of_frame[f]].world_from_cam.inverse();
    const std::vector<RingMatch> match =
        MatchRings(RingsInCamera(gt, gt_world_from_cam[f].inverse()),
                   RingsInCamera({r}, rec_cam_from_world), options);
    if (match.empty()) {
      ++mp.rings_unmatched;
    } else {
      holders[match.front().gt].push_back(r.label);
      mp.ring_matches.back().gt_id = gt[match.front().gt].label;
    }
  }
  for (size_t g = 0; g < gt.size(); ++g) {
    if (!seen[g]) continue;
    mp.seen_folds.push_back({gt[g].label, holders[g]});
    if (holders[g].empty()) ++mp.not_held;
    if (holders[g].size() == 1) ++mp.held_once;
    if (holders[g].size() >= 2) ++mp.held_more;
  }
  return mp;
}

// ATE: Sim(3) always; SE(3) when metric, or SE(3) after the fold scale when there is one.
void ScoreAte(const AlignedFrames& frames, const FoldMetrics& fo, TrajectoryMetrics* tm) {
  if (!frames.has_gt()) return;
  const Points3d est_pos = frames.EstPositions();
  const Points3d gt_pos = frames.GtPositions();
  if (absl::StatusOr<AteResult> a = ComputeAte(est_pos, gt_pos, true); a.ok()) tm->ate_sim3 = *a;
  if (frames.rec->metric_scale) {
    if (absl::StatusOr<AteResult> a = ComputeAte(est_pos, gt_pos, false); a.ok()) tm->ate_se3 = *a;
  } else if (HasFoldScale(fo)) {
    Points3d scaled = est_pos;
    for (Eigen::Vector3d& p : scaled) p *= fo.scale;
    if (absl::StatusOr<AteResult> a = ComputeAte(scaled, gt_pos, false); a.ok()) {
      tm->ate_se3_scaled = *a;
    }
  }
}

// The scale for motion, RPE and travel: metric, the fold scale, else the Sim(3) scale.
MotionScale ChooseMotionScale(bool metric_scale, const FoldMetrics& fo,
                              const TrajectoryMetrics& tm) {
  MotionScale m;
  if (metric_scale) {
    m.source = "metric";
  } else if (HasFoldScale(fo)) {
    m.scale = fo.scale;
    m.source = "fold 0#";
  } else if (tm.ate_sim3) {
    m.scale = tm.ate_sim3->scale;
    m.source = "sim3";
  }
  return m;
}

// Motion (Table II): ref_from_last, estimated (scaled) vs true. Needs GT poses and two frames.
MotionMetrics ScoreMotion(const AlignedFrames& frames, const MotionScale& scale,
                          const EvalOptions& options) {
  MotionMetrics mo;
  if (!frames.has_gt() || frames.last <= frames.ref) return mo;
  mo.available = true;
  mo.ref_index = frames.ref;
  mo.last_index = frames.last;
  mo.scale = scale.scale;
  mo.scale_source = scale.source;
  const Eigen::Isometry3d est = frames.EstRefFrom(frames.last);
  const Eigen::Isometry3d gt = frames.GtRefFrom(frames.last);
  mo.t_gt_mm = gt.translation();
  mo.t_est_mm = scale.scale * est.translation();
  mo.r_gt_deg = RotationVector(gt.rotation()) * kRadToDeg;
  mo.r_est_deg = RotationVector(est.rotation()) * kRadToDeg;
  mo.translation_gt_mm = mo.t_gt_mm.norm();
  mo.rotation_gt_deg = mo.r_gt_deg.norm();
  mo.translation_error_mm = (mo.t_est_mm - mo.t_gt_mm).norm();
  mo.rotation_error_deg = (mo.r_est_deg - mo.r_gt_deg).norm();
  mo.rotation_geodesic_error_deg = RotationAngleDeg(gt.rotation().transpose() * est.rotation());
  if (mo.translation_gt_mm >= options.min_translation_for_pct_mm && mo.translation_gt_mm > 0) {
    mo.translation_error_pct = 100.0 * mo.translation_error_mm / mo.translation_gt_mm;
  }
  if (mo.rotation_gt_deg >= options.min_rotation_for_pct_deg && mo.rotation_gt_deg > 0) {
    mo.rotation_error_pct = 100.0 * mo.rotation_error_deg / mo.rotation_gt_deg;
  }
  return mo;
}

// RPE over options.rpe_gap_frames: RMSE of the relative pose errors of every lined frame pair
// i, i + gap (estimated translation scaled).
void ScoreRpe(const AlignedFrames& frames, const MotionScale& scale, const EvalOptions& options,
              TrajectoryMetrics* tm) {
  tm->rpe_gap_frames = options.rpe_gap_frames;
  tm->rpe_scale = scale.scale;
  tm->rpe_scale_source = scale.source;
  if (!frames.has_gt()) return;
  const int n = static_cast<int>(frames.line_of_frame.size());
  std::vector<double> dt_sq, dr_sq;
  for (int i : frames.lined) {
    const int j = i + options.rpe_gap_frames;
    if (j >= n || frames.line_of_frame[j] < 0) continue;
    const Eigen::Isometry3d rel_gt = frames.GtRefFrom(i).inverse() * frames.GtRefFrom(j);
    Eigen::Isometry3d rel_est = frames.EstRefFrom(i).inverse() * frames.EstRefFrom(j);
    rel_est.translation() *= scale.scale;
    const Eigen::Isometry3d err = rel_gt.inverse() * rel_est;
    dt_sq.push_back(err.translation().squaredNorm());
    const double a = RotationAngleDeg(err.rotation());
    dr_sq.push_back(a * a);
  }
  tm->rpe_pairs = static_cast<int>(dt_sq.size());
  tm->rpe_translation_rmse_mm = ScaleRmse(dt_sq);
  tm->rpe_rotation_rmse_deg = ScaleRmse(dr_sq);
}

// Travel distance: the true path over every frame from the reference to the last, the
// estimated (scaled) path over the lined frames.
// The last lined frame's record (frames.jsonl): its reported travel and distance from the
// start, scaled as the trajectory, against the truth's path and the truth's distance from the
// start (TravelMeter over the true positions, step options.travel_truth_step_mm).
void ScoreReportedTravel(const AlignedFrames& frames, const MotionScale& scale,
                         const EvalOptions& options, TrajectoryMetrics* tm) {
  const int line = MatchRecords(*frames.truth, *frames.rec, options).line_of_frame[frames.last];
  if (line < 0) return;
  const FrameRecord* last = &frames.rec->frames[line];
  TravelMeter truth(options.travel_truth_step_mm);
  for (int i = frames.ref; i <= frames.last; ++i) {
    const Eigen::Isometry3d gt = frames.GtRefFrom(i);
    truth.Add(gt.translation(), gt.linear().col(2));
  }
  tm->reported_travel_mm = scale.scale * last->travel_distance_mm;
  tm->reported_from_start_mm = scale.scale * last->distance_from_start_mm;
  tm->from_start_gt_mm = truth.distance_from_start();
  if (tm->travel_gt_mm > 0) {
    tm->reported_travel_error_pct = 100.0 * std::abs(*tm->reported_travel_mm - tm->travel_gt_mm) / tm->travel_gt_mm;
    tm->reported_from_start_error_pct =
        100.0 * std::abs(*tm->reported_from_start_mm - *tm->from_start_gt_mm) / tm->travel_gt_mm;
  }
}

void ScoreTravel(const AlignedFrames& frames, const MotionScale& scale, const EvalOptions& options,
                 TrajectoryMetrics* tm) {
  tm->travel_scale = scale.scale;
  tm->travel_scale_source = scale.source;
  if (!frames.has_gt() || frames.last <= frames.ref) return;
  tm->travel_available = true;
  Points3d gt_path;
  for (int i = frames.ref; i <= frames.last; ++i)
    gt_path.push_back(frames.GtRefFrom(i).translation());
  tm->travel_gt_mm = PathLength(gt_path);
  tm->travel_est_mm = scale.scale * PathLength(frames.EstPositions());
  tm->travel_error_mm = std::abs(tm->travel_est_mm - tm->travel_gt_mm);
  tm->travel_error_pct =
      tm->travel_gt_mm > 0 ? 100.0 * tm->travel_error_mm / tm->travel_gt_mm : 0.0;
  const Eigen::Vector3d t_est = scale.scale * frames.EstRefFrom(frames.last).translation();
  tm->end_point_error_mm = (t_est - frames.GtRefFrom(frames.last).translation()).norm();
  if (tm->travel_gt_mm > 0) {
    tm->end_point_error_pct = 100.0 * *tm->end_point_error_mm / tm->travel_gt_mm;
  }
  ScoreReportedTravel(frames, scale, options, tm);
}

// ---- dense depth ----

// Every estimate matched by timestamp to a frame with GT depth, scored and averaged. Frames
// without GT depth, or without a valid pixel, are left unscored.
absl::StatusOr<DepthMetrics> ScoreDenseDepth(const GroundTruth& truth, const Reconstruction& rec,
                                             const EvalOptions& options) {
  DepthMetrics de;
  de.cap_mm = options.depth_cap_mm;
  de.estimates = static_cast<int>(rec.depth.size());
  if (truth.depth_mm && !rec.depth.empty()) {
    std::vector<double> depth_stamps;
    for (const DepthEstimate& d : rec.depth) depth_stamps.push_back(d.timestamp_s);
    const FrameMatch dm =
        MatchTimestamps(truth.frame_timestamps_s, depth_stamps, options.timestamp_tolerance_s);
    const cv::Mat valid = truth.camera.ValidMask();
    for (int i = 0; i < static_cast<int>(dm.line_of_frame.size()); ++i) {
      if (dm.line_of_frame[i] < 0) continue;
      absl::StatusOr<cv::Mat> gt = truth.depth_mm(i);
      if (!gt.ok()) {
        if (gt.status().code() == absl::StatusCode::kNotFound) continue;
        return gt.status();
      }
      absl::StatusOr<DepthFrameErrors> e = EvaluateDepthFrame(rec.depth[dm.line_of_frame[i]].depth,
                                                              *gt, valid, options.depth_cap_mm);
      if (!e.ok()) {
        if (e.status().code() == absl::StatusCode::kFailedPrecondition) continue;
        return absl::Status(e.status().code(),
                            absl::StrCat("frame ", i, ": ", e.status().message()));
      }
      ++de.frames_scored;
      de.abs_rel += e->abs_rel;
      de.rmse_mm += e->rmse_mm;
      de.delta_1_25 += e->delta_1_25;
    }
    if (de.frames_scored > 0) {
      de.available = true;
      de.abs_rel /= de.frames_scored;
      de.rmse_mm /= de.frames_scored;
      de.delta_1_25 /= de.frames_scored;
    }
  }
  de.estimates_unscored = de.estimates - de.frames_scored;
  return de;
}

// ---- front end and coverage ----

std::optional<double> Pct(int count, int of) {
  if (of <= 0) return std::nullopt;
  return 100.0 * count / of;
}

// Lumen found and right, posed, frame times: from the records matched to frames by timestamp.
void ScoreFrameRecords(const GroundTruth& truth, const Reconstruction& rec,
                       const EvalOptions& options, FrontEndMetrics* fe) {
  const FrameMatch fm = MatchRecords(truth, rec, options);
  const auto record_of = [&](int frame) -> const FrameRecord* {
    const int line = fm.line_of_frame[frame];
    return line >= 0 ? &rec.frames[line] : nullptr;
  };
  std::vector<double> total_ms;
  for (int i = 0; i < fe->frames; ++i) {
    const FrameRecord* r = record_of(i);
    if (r == nullptr) continue;
    ++fe->frames_recorded;
    if (r->lumen_found) ++fe->lumen_found;
    if (r->has_pose) ++fe->posed;
    if (r->total_ms) total_ms.push_back(*r->total_ms);
  }
  fe->lumen_found_pct = Pct(fe->lumen_found, fe->frames);
  fe->posed_pct = Pct(fe->posed, fe->frames);
  fe->frames_timed = static_cast<int>(total_ms.size());
  if (!total_ms.empty()) {
    fe->frame_time_median_ms = Median(total_ms);
    fe->frame_time_max_ms = *std::max_element(total_ms.begin(), total_ms.end());
  }
  if (!truth.lumen) return;
  fe->lumen_truth_available = true;
  fe->lumen_right_radius_px =
      options.lumen_right_fraction * std::min(truth.camera.width_px(), truth.camera.height_px());
  std::vector<double> error_px;
  for (const io::LumenTruth& t : *truth.lumen) {
    if (!t.in_view || t.index >= fe->frames) continue;
    ++fe->lumen_truth_frames;
    const FrameRecord* r = record_of(t.index);
    if (r == nullptr || !r->lumen_found) continue;
    const double e = (r->lumen_centre_px - t.centre_px).norm();
    error_px.push_back(e);
    if (e <= fe->lumen_right_radius_px) ++fe->lumen_right;
  }
  fe->lumen_right_pct = Pct(fe->lumen_right, fe->lumen_truth_frames);
  fe->lumen_centre_scored = static_cast<int>(error_px.size());
  if (!error_px.empty()) {
    fe->lumen_centre_error_median_px = Median(error_px);
    fe->lumen_centre_error_p90_px = Quantile(error_px, 0.9);
  }
}

// Fold recall and precision from the fold rows (matching as for Tables I and III).
void ScoreFoldCoverage(const FoldMetrics& fo, const std::vector<FoldRing>& rec_rings,
                       const EvalOptions& options, FrontEndMetrics* fe) {
  fe->recall_max_depth_mm = options.recall_max_depth_mm;
  if (!fo.available) return;
  for (const FoldRow& row : fo.rows) {
    if (!row.visible || row.depth_gt_mm > options.recall_max_depth_mm) continue;
    ++fe->fold_recall_gt;
    if (row.rec_id) ++fe->fold_recall_matched;
  }
  fe->fold_recall_pct = Pct(fe->fold_recall_matched, fe->fold_recall_gt);
  for (const FoldRing& ring : rec_rings) {
    if (static_cast<int>(ring.points_world_mm.size()) >= options.min_ring_points) {
      ++fe->fold_precision_rings;
    }
  }
  fe->fold_precision_matched = fo.matched;  // each matched GT fold holds one reconstructed ring
  fe->fold_precision_pct = Pct(fe->fold_precision_matched, fe->fold_precision_rings);
}

FrontEndMetrics ScoreFrontEnd(const GroundTruth& truth, const Reconstruction& rec,
                              const FoldMetrics& fo, const EvalOptions& options) {
  FrontEndMetrics fe;
  fe.frames = static_cast<int>(truth.frame_timestamps_s.size());
  fe.available = !rec.frames.empty();
  if (fe.available) ScoreFrameRecords(truth, rec, options, &fe);
  ScoreFoldCoverage(fo, rec.folds.folds, options, &fe);
  return fe;
}

// ---- pose confidence and the scale per reference ----

// A posed frame's ref_from_frame against the truth's (PoseConfidenceMetrics' selection).
struct ScoredPose {
  int64_t reference_index = 0;
  double confidence = 0.0;
  Eigen::Isometry3d est, gt;
};

std::vector<ScoredPose> ScoredPoses(const GroundTruth& truth, const Reconstruction& rec,
                                    const EvalOptions& options) {
  const FrameMatch fm = MatchRecords(truth, rec, options);
  std::map<int64_t, int> frame_of_index;  // the client's index -> the sequence's frame
  for (size_t f = 0; f < fm.line_of_frame.size(); ++f) {
    if (fm.line_of_frame[f] >= 0) frame_of_index[rec.frames[fm.line_of_frame[f]].index] = static_cast<int>(f);
  }
  const std::vector<Eigen::Isometry3d>& world_from_cam = *truth.world_from_cam;
  std::vector<ScoredPose> out;
  for (size_t f = 0; f < fm.line_of_frame.size(); ++f) {
    if (fm.line_of_frame[f] < 0) continue;
    const FrameRecord& r = rec.frames[fm.line_of_frame[f]];
    if (!r.has_pose || !r.ref_from_frame || r.reference_index == r.index) continue;
    const auto ref = frame_of_index.find(r.reference_index);
    if (ref == frame_of_index.end()) continue;
    out.push_back({r.reference_index, r.pose_confidence, *r.ref_from_frame,
                   world_from_cam[ref->second].inverse() * world_from_cam[f]});
  }
  return out;
}

PoseConfidenceMetrics ScorePoseConfidence(const std::vector<ScoredPose>& poses,
                                          const EvalOptions& options) {
  PoseConfidenceMetrics pc;
  pc.available = true;
  std::vector<double> confidence, rotation_deg, direction_confidence, direction_deg;
  for (const ScoredPose& p : poses) {
    confidence.push_back(p.confidence);
    rotation_deg.push_back(RotationAngleDeg(p.gt.linear().transpose() * p.est.linear()));
    const Eigen::Vector3d t_est = p.est.translation();
    if (p.gt.translation().norm() >= options.min_translation_for_pct_mm && t_est.norm() > 0.0) {
      direction_confidence.push_back(p.confidence);
      direction_deg.push_back(AngleBetweenDeg(t_est, p.gt.translation()));
    }
  }
  pc.frames_scored = static_cast<int>(confidence.size());
  pc.direction_scored = static_cast<int>(direction_deg.size());
  pc.rho_rotation = SpearmanRho(confidence, rotation_deg);
  pc.rho_direction = SpearmanRho(direction_confidence, direction_deg);
  if (confidence.empty()) return pc;
  pc.confidence_median = Median(confidence);
  std::vector<double> confident, doubtful;
  for (size_t i = 0; i < confidence.size(); ++i) {
    (confidence[i] >= *pc.confidence_median ? confident : doubtful).push_back(rotation_deg[i]);
  }
  if (!confident.empty()) pc.rotation_error_median_confident_deg = Median(confident);
  if (!doubtful.empty()) pc.rotation_error_median_doubtful_deg = Median(doubtful);
  return pc;
}

ReferenceScaleMetrics ScoreReferenceScales(const std::vector<ScoredPose>& poses,
                                           const EvalOptions& options) {
  ReferenceScaleMetrics rs;
  rs.available = true;
  double dot = 0.0, est2 = 0.0;
  ReferenceScaleSegment segment;
  const auto close_segment = [&]() {
    if (segment.frames > 0 && est2 > 0.0) {
      segment.scale = dot / est2;
      rs.segments.push_back(segment);
    }
    segment = ReferenceScaleSegment();
    dot = est2 = 0.0;
  };
  for (const ScoredPose& p : poses) {
    if (p.gt.translation().norm() < options.min_translation_for_pct_mm) continue;
    if (segment.frames > 0 && p.reference_index != segment.reference_index) close_segment();
    segment.reference_index = p.reference_index;
    ++segment.frames;
    dot += p.gt.translation().dot(p.est.translation());
    est2 += p.est.translation().squaredNorm();
  }
  close_segment();
  if (rs.segments.empty()) return rs;
  std::vector<double> drift_pct;
  for (size_t k = 1; k < rs.segments.size(); ++k) {
    drift_pct.push_back(100.0 * std::abs(rs.segments[k].scale / rs.segments[k - 1].scale - 1.0));
  }
  rs.switches_scored = static_cast<int>(drift_pct.size());
  if (!drift_pct.empty()) {
    rs.drift_median_pct = Median(drift_pct);
    rs.drift_max_pct = *std::max_element(drift_pct.begin(), drift_pct.end());
  }
  rs.last_to_first_ratio = rs.segments.back().scale / rs.segments.front().scale;
  return rs;
}

// Both sections from the per-frame records; unavailable without true poses or records.
void ScorePoses(const GroundTruth& truth, const Reconstruction& rec, const EvalOptions& options,
                EvalReport* report) {
  if (!truth.world_from_cam || rec.frames.empty()) return;
  const std::vector<ScoredPose> poses = ScoredPoses(truth, rec, options);
  report->pose_confidence = ScorePoseConfidence(poses, options);
  report->reference_scale = ScoreReferenceScales(poses, options);
}

}  // namespace

// ---- Evaluate ----------------------------------------------------------------------------

absl::StatusOr<EvalReport> Evaluate(const GroundTruth& truth, const Reconstruction& rec,
                                    const EvalOptions& options) {
  if (absl::Status st = CheckInputs(truth, rec, options); !st.ok()) return st;
  EvalReport report;
  report.sequence = truth.name;
  report.options = options;
  if (rec.trajectory.empty()) {  // no frame posed: the front end alone
    report.trajectory.frames = static_cast<int>(truth.frame_timestamps_s.size());
    report.trajectory.has_gt = truth.world_from_cam.has_value();
    report.front_end = ScoreFrontEnd(truth, rec, report.folds, options);
    ScorePoses(truth, rec, options, &report);
    return report;
  }
  absl::StatusOr<AlignedFrames> frames = AlignFrames(truth, rec, options, &report.trajectory);
  if (!frames.ok()) return frames.status();
  report.folds = ScoreFolds(*frames, options);
  report.model_pass = ScoreModelPass(*frames, options);
  ScoreAte(*frames, report.folds, &report.trajectory);
  const MotionScale scale = ChooseMotionScale(rec.metric_scale, report.folds, report.trajectory);
  report.motion = ScoreMotion(*frames, scale, options);
  ScoreRpe(*frames, scale, options, &report.trajectory);
  ScoreTravel(*frames, scale, options, &report.trajectory);
  absl::StatusOr<DepthMetrics> depth = ScoreDenseDepth(truth, rec, options);
  if (!depth.ok()) return depth.status();
  report.depth = *depth;
  report.front_end = ScoreFrontEnd(truth, rec, report.folds, options);
  ScorePoses(truth, rec, options, &report);
  return report;
}

absl::StatusOr<EvalReport> Evaluate(const io::Sequence& seq, const Reconstruction& rec,
                                    const EvalOptions& options) {
  return Evaluate(GroundTruthOf(seq), rec, options);
}

}  // namespace haustra::eval
