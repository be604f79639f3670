#include "core/pipeline/bam.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <random>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"

namespace haustra {
namespace {

using Clock = std::chrono::steady_clock;
constexpr double kTwoPi = 6.283185307179586;

double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

double Median(std::vector<double> v) {
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  if (v.size() % 2 == 1) return v[mid];
  const double hi = v[mid];
  return 0.5 * (hi + *std::max_element(v.begin(), v.begin() + mid));
}

// The weighted median of (value, weight) pairs: the least value at which the weights reach half
// of their total.
double WeightedMedian(std::vector<std::pair<double, double>> value_weight) {
  std::sort(value_weight.begin(), value_weight.end());
  double total = 0.0;
  for (const auto& vw : value_weight) total += vw.second;
  double acc = 0.0;
  for (const auto& [v, w] : value_weight) {
    acc += w;
    if (acc >= 0.5 * total) return v;
  }
  return value_weight.back().first;
}

// Shape of a fused ring about the lumen axis (the line through the ring's centroid along the
// observations' mean lumen direction): the relative spread of the fused points' distances to
// that axis (std / mean) and the median distance of the observations' points to the fused
// ring, relative to the ring's mean radius (the residual after fusion).
struct RingShape {
  double radial_spread = 0.0;
  double residual = 0.0;
};

RingShape MeasureRing(const RegisteredFold& fold, const std::vector<FoldObservation>& observations) {
  RingShape out;
  const auto& pts = fold.points_world_mm;
  if (pts.size() < 3) return out;
  Eigen::Vector3d axis = Eigen::Vector3d::Zero(), centre = Eigen::Vector3d::Zero();
  for (const auto& o : observations) axis += o.lumen_axis_world;
  axis = axis.norm() > 1e-12 ? axis.normalized() : Eigen::Vector3d::UnitZ();
  for (const auto& p : pts) centre += p;
  centre /= static_cast<double>(pts.size());
  std::vector<double> radius;
  radius.reserve(pts.size());
  double mean = 0.0;
  for (const auto& p : pts) {
    const Eigen::Vector3d v = p - centre;
    radius.push_back((v - v.dot(axis) * axis).norm());
    mean += radius.back();
  }
  mean /= static_cast<double>(radius.size());
  if (!(mean > 1e-12)) return out;
  double var = 0.0;
  for (double r : radius) var += (r - mean) * (r - mean);
  out.radial_spread = std::sqrt(var / radius.size()) / mean;
  std::vector<double> dist;
  for (const auto& o : observations) {
    for (const auto& q : o.points_world_mm) {
      double best = std::numeric_limits<double>::infinity();
      for (const auto& p : pts) best = std::min(best, (q - p).squaredNorm());
      dist.push_back(std::sqrt(best));
    }
  }
  if (!dist.empty()) out.residual = Median(std::move(dist)) / mean;
  return out;
}

// Median distance of a's points to b's nearest points, relative to b's mean distance from its
// centroid.
double RelativeDistance(const Points3d& a, const Points3d& b) {
  if (a.empty() || b.size() < 3) return std::numeric_limits<double>::infinity();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const auto& p : b) centre += p;
  centre /= static_cast<double>(b.size());
  double radius = 0.0;
  for (const auto& p : b) radius += (p - centre).norm();
  radius /= static_cast<double>(b.size());
  if (!(radius > 1e-12)) return std::numeric_limits<double>::infinity();
  std::vector<double> dist;
  dist.reserve(a.size());
  for (const auto& q : a) {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& p : b) best = std::min(best, (q - p).squaredNorm());
    dist.push_back(std::sqrt(best));
  }
  return Median(std::move(dist)) / radius;
}

}  // namespace

absl::Status FusionOptions::Validate() const {
  if (azimuth_bins < 8) return absl::InvalidArgumentError("azimuth_bins must be >= 8");
  if (!(closed_coverage > 0.0 && closed_coverage <= 1.0))
    return absl::InvalidArgumentError("closed_coverage must be in (0, 1]");
  if (!(min_bin_observation_fraction >= 0.0 && min_bin_observation_fraction <= 1.0))
    return absl::InvalidArgumentError("min_bin_observation_fraction must be in [0, 1]");
  if (smoothing_half_bins < 0) return absl::InvalidArgumentError("smoothing_half_bins must be >= 0");
  if (min_observations < 1) return absl::InvalidArgumentError("min_observations must be >= 1");
  if (!(min_coverage >= 0.0 && min_coverage <= 1.0)) return absl::InvalidArgumentError("min_coverage must be in [0, 1]");
  if (!(min_observation_fraction >= 0.0 && min_observation_fraction <= 1.0))
    return absl::InvalidArgumentError("min_observation_fraction must be in [0, 1]");
  if (!(max_fusion_residual > 0.0)) return absl::InvalidArgumentError("max_fusion_residual must be > 0");
  if (!(max_radial_spread > 0.0)) return absl::InvalidArgumentError("max_radial_spread must be > 0");
  if (!(max_duplicate_distance_fraction >= 0.0))
    return absl::InvalidArgumentError("max_duplicate_distance_fraction must be >= 0");
  return absl::OkStatus();
}

RegisteredFold FuseFold(int label, const std::vector<FoldObservation>& observations,
                        const FusionOptions& options, RegisteredFold* as_observed) {
  RegisteredFold fold;
  fold.label = label;
  // Before the planar step the ring as observed is the fold itself.
  auto unplanar = [&]() {
    if (as_observed != nullptr) *as_observed = fold;
    return fold;
  };
  if (observations.empty()) return unplanar();
  Eigen::Vector3d axis = Eigen::Vector3d::Zero(), centre = Eigen::Vector3d::Zero();
  size_t total = 0;
  fold.first_frame = observations.front().frame_index;
  fold.last_frame = observations.front().frame_index;
  bool any_closed = false;
  for (const auto& o : observations) {
    axis += o.lumen_axis_world;
    for (const auto& p : o.points_world_mm) centre += p;
    total += o.points_world_mm.size();
    fold.first_frame = std::min(fold.first_frame, o.frame_index);
    fold.last_frame = std::max(fold.last_frame, o.frame_index);
    any_closed = any_closed || o.closed;
  }
  fold.observations = static_cast<int>(observations.size());
  if (total == 0) return unplanar();
  centre /= static_cast<double>(total);
  axis = axis.norm() > 1e-12 ? axis.normalized() : Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d helper = std::abs(axis.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  const Eigen::Vector3d e1 = axis.cross(helper).normalized();
  const Eigen::Vector3d e2 = axis.cross(e1);
  const int bins = options.azimuth_bins;
  auto bin_of = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3d r = p - centre;
    double az = std::atan2(r.dot(e2), r.dot(e1));
    if (az < 0) az += kTwoPi;
    return std::min(bins - 1, static_cast<int>(az / kTwoPi * bins));
  };
  // Per bin: one mean point per observation.
  std::vector<std::vector<Eigen::Vector3d>> per_bin(bins);
  for (const auto& o : observations) {
    std::vector<Eigen::Vector3d> sum(bins, Eigen::Vector3d::Zero());
    std::vector<int> count(bins, 0);
    for (const auto& p : o.points_world_mm) {
      const int b = bin_of(p);
      sum[b] += p;
      ++count[b];
    }
    for (int b = 0; b < bins; ++b)
      if (count[b] > 0) per_bin[b].push_back(sum[b] / count[b]);
  }
  const size_t min_obs = std::max<size_t>(
      1, static_cast<size_t>(std::ceil(options.min_bin_observation_fraction * observations.size())));
  int covered = 0;
  std::vector<int> bin_ids;
  for (int b = 0; b < bins; ++b) {
    const auto& v = per_bin[b];
    if (v.size() < min_obs) continue;
    ++covered;
    bin_ids.push_back(b);
    Eigen::Vector3d m;
    for (int k = 0; k < 3; ++k) {
      std::vector<double> comp;
      comp.reserve(v.size());
      for (const auto& p : v) comp.push_back(p[k]);
      m[k] = Median(std::move(comp));
    }
    fold.points_world_mm.push_back(m);
  }
  fold.closed = any_closed && covered >= options.closed_coverage * bins;
  if (covered < options.min_coverage * bins) {
    fold.points_world_mm.clear();  // too short an arc: not part of the model
    return unplanar();
  }
  // Smoothing over neighbouring covered bins, of each point's distance from the axis and its
  // position along it (cylindrical coordinates about the centroid and the lumen axis), at its
  // own azimuth: the noise of the fused points (mostly the brightness depth's, along the rays)
  // is removed without the shrinking of the ring that averaging the points themselves gives
  // (a mean over +-theta of a circle's points lies at sin(theta) / theta of its radius).
  auto smooth = [&](Points3d* points) {
    const int hs = options.smoothing_half_bins;
    const int m = static_cast<int>(points->size());
    if (!(hs > 0 && m > 2 * hs + 1)) return;
    std::vector<double> az(m), radius(m), height(m);
    for (int i = 0; i < m; ++i) {
      const Eigen::Vector3d r = (*points)[i] - centre;
      const double x = r.dot(e1), y = r.dot(e2);
      az[i] = std::atan2(y, x);
      radius[i] = std::hypot(x, y);
      height[i] = r.dot(axis);
    }
    Points3d smoothed(m);
    for (int i = 0; i < m; ++i) {
      double sum_r = 0.0, sum_h = 0.0;
      int count = 0;
      for (int k = -hs; k <= hs; ++k) {
        int j = i + k;
        if (fold.closed) {
          j = (j % m + m) % m;
        } else if (j < 0 || j >= m) {
          continue;
        }
        // Only bins that are neighbours in azimuth (no smoothing across a gap).
        int gap = std::abs(bin_ids[j] - bin_ids[i]);
        gap = std::min(gap, bins - gap);
        if (gap > hs) continue;
        sum_r += radius[j];
        sum_h += height[j];
        ++count;
      }
      const double r = sum_r / count, h = sum_h / count;
      smoothed[i] = centre + h * axis + r * (std::cos(az[i]) * e1 + std::sin(az[i]) * e2);
    }
    *points = std::move(smoothed);
  };
  if (options.planar_rings && as_observed != nullptr) {
    *as_observed = fold;
    smooth(&as_observed->points_world_mm);
    as_observed->circumference_mm = PolylineLength(as_observed->points_world_mm, as_observed->closed);
  }
  if (options.planar_rings && !fold.points_world_mm.empty()) {
    // Each point moved along its ray from the observing cameras (their mean centre) onto the
    // plane through the points' median height, perpendicular to the lumen axis: the image
    // position of the ridge is kept, its distance (the brightness depth's error, which differs
    // around a ring with the wall's slant and the light) becomes the plane's.
    Eigen::Vector3d camera = Eigen::Vector3d::Zero();
    for (const auto& o : observations) camera += o.camera_centre_world;
    camera /= static_cast<double>(observations.size());
    std::vector<double> h;
    for (const auto& p : fold.points_world_mm) h.push_back((p - centre).dot(axis));
    const Eigen::Vector3d on_plane = centre + Median(h) * axis;
    for (auto& p : fold.points_world_mm) {
      const Eigen::Vector3d d = p - camera;
      const double denom = d.dot(axis);
      if (denom < 1e-9 * d.norm()) continue;  // a ray along the plane: left as it is
      p = camera + ((on_plane - camera).dot(axis) / denom) * d;
    }
  }
  smooth(&fold.points_world_mm);
  fold.circumference_mm = PolylineLength(fold.points_world_mm, fold.closed);
  return options.planar_rings ? fold : unplanar();
}

std::vector<RegisteredFold> DropDoubledRings(std::vector<RegisteredFold> folds,
                                             const std::vector<double>& residuals,
                                             double max_distance_fraction) {
  std::vector<size_t> order(folds.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  auto residual = [&](size_t i) { return i < residuals.size() ? residuals[i] : 0.0; };
  // Strongest first: closed before open, then the observations that agree best.
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    if (folds[a].closed != folds[b].closed) return folds[a].closed;
    return residual(a) < residual(b);
  });
  std::vector<RegisteredFold> out;
  for (size_t i : order) {
    bool doubled = false;
    for (const auto& k : out) {
      if (max_distance_fraction > 0.0 &&
          RelativeDistance(folds[i].points_world_mm, k.points_world_mm) < max_distance_fraction) {
        doubled = true;
        break;
      }
    }
    if (!doubled) out.push_back(std::move(folds[i]));
  }
  std::sort(out.begin(), out.end(), [](const RegisteredFold& a, const RegisteredFold& b) { return a.label < b.label; });
  return out;
}

absl::Status BamOptions::Validate() const {
  if (auto s = frame.Validate(); !s.ok()) return s;
  if (auto s = flow.Validate(); !s.ok()) return s;
  if (auto s = registry.Validate(); !s.ok()) return s;
  if (auto s = motion.Validate(); !s.ok()) return s;
  if (auto s = fusion.Validate(); !s.ok()) return s;
  if (auto s = epipolar.Validate(); !s.ok()) return s;
  if (auto s = tracks.Validate(); !s.ok()) return s;
  if (auto s = track_epipolar.Validate(); !s.ok()) return s;
  if (epipolar_contour_stride < 1) return absl::InvalidArgumentError("epipolar_contour_stride must be >= 1");
  if (correspondence_stride < 1) return absl::InvalidArgumentError("correspondence_stride must be >= 1");
  if (epipolar_corners < 0) return absl::InvalidArgumentError("epipolar_corners must be >= 0");
  if (!(scale_parallax_exponent >= 0.0 && scale_parallax_exponent <= 4.0))
    return absl::InvalidArgumentError("scale_parallax_exponent must be in [0, 4]");
  if (epipolar_lumen_start < 0 || epipolar_lumen_start > 2) return absl::InvalidArgumentError("epipolar_lumen_start must be 0, 1 or 2");
  if (!(epipolar_grid_max_off_axis_deg > 0.0)) return absl::InvalidArgumentError("epipolar_grid_max_off_axis_deg must be > 0");
  if (!(epipolar_grid_fraction > 0.0)) return absl::InvalidArgumentError("epipolar_grid_fraction must be > 0");
  if (!(min_triangulation_weight > 0.0)) return absl::InvalidArgumentError("min_triangulation_weight must be > 0");
  if (!(min_triangulation_parallax_rad >= 0.0)) return absl::InvalidArgumentError("min_triangulation_parallax_rad < 0");
  if (!(correspondence_distance_fraction > 0.0))
    return absl::InvalidArgumentError("correspondence_distance_fraction must be > 0");
  if (!(min_common_label_fraction >= 0.0 && min_common_label_fraction <= 1.0))
    return absl::InvalidArgumentError("min_common_label_fraction must be in [0, 1]");
  if (pose_smoothing_frames < 1) return absl::InvalidArgumentError("pose_smoothing_frames must be >= 1");
  if (!(max_reference_flow_fraction > 0.0))
    return absl::InvalidArgumentError("max_reference_flow_fraction must be > 0");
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

class BamReconstructor : public Reconstructor {
 public:
  BamReconstructor(const Camera& camera, const LightCalibration& light, BamOptions options)
      : camera_(camera),
        light_(light),
        options_(std::move(options)),
        valid_mask_(camera.ValidMask()),
        registry_(options_.registry),
        tracks_(options_.tracks),
        rng_(static_cast<std::mt19937::result_type>(options_.seed)) {
    const double step = std::max(2.0, options_.epipolar_grid_fraction * std::min(camera.width_px(), camera.height_px()));
    const double min_ray_z = std::cos(options_.epipolar_grid_max_off_axis_deg * M_PI / 180.0);
    for (double y = step / 2; y < camera.height_px(); y += step) {
      for (double x = step / 2; x < camera.width_px(); x += step) {
        const Eigen::Vector2d px(x, y);
        if (valid_mask_.at<uint8_t>(static_cast<int>(y), static_cast<int>(x)) == 0) continue;
        const auto ray = camera.Unproject(px);
        if (!ray || ray->normalized().z() < min_ray_z) continue;
        grid_px_.push_back(px);
        grid_rays_.push_back(*ray);
      }
    }
  }

  absl::StatusOr<FrameResult> ProcessFrame(const FrameInput& frame) override;
  ReconstructionModel Model() const override;
  std::string_view pipeline_name() const override { return "bam"; }

 private:
  void MakeReference(const FrameFolds& folds, FrameResult* r);
  void Record(const FrameResult& r, const Eigen::Vector3d& lumen_ray);
  // Omega from the feature tracks (BamOptions::use_track_motion), the length of its translation
  // from the contour correspondences q (reference) <-> p (target).
  absl::StatusOr<MotionEstimate> TrackMotion(const Points3d& q, const Points3d& p,
                                             const absl::StatusOr<MotionEstimate>& start) const;

  Camera camera_;
  LightCalibration light_;
  BamOptions options_;
  cv::Mat valid_mask_;
  LabelRegistry registry_;
  FeatureTracks tracks_;
  std::mt19937 rng_;
  std::optional<int64_t> last_index_;

  // The current reference.
  bool has_reference_ = false;
  int64_t reference_index_ = -1;
  cv::Mat reference_gray_;
  Eigen::Vector2d reference_lumen_px_ = Eigen::Vector2d::Zero();
  std::map<int, FoldContour> reference_folds_;  // label -> fold (points_px, points_cam_mm)
  Eigen::Isometry3d world_from_ref_ = Eigen::Isometry3d::Identity();
  BestOmega best_;
  // The last epipolar motion (unit translation) against the current reference: the next frame's
  // start (BamOptions::epipolar_warm_start).
  std::optional<Eigen::Isometry3d> last_epipolar_unit_;
  // A frame has been registered by the epipolar motion against the current reference.
  bool epipolar_registered_ = false;
  // The last flow from the current reference (BamOptions::chain_flow).
  cv::Mat last_flow_;
  FlowWorkspace flow_workspace_;

  // Triangulated distances of the current reference's contour points: label -> per point the
  // (distance, weight) samples from the targets.
  struct Samples { std::vector<std::vector<std::pair<double, double>>> per_point; };
  std::map<int, Samples> triangulated_;
  // The epipolar points besides the contours (a grid, or the reference's corners) and their rays.
  std::vector<Eigen::Vector2d> grid_px_;
  std::vector<Eigen::Vector3d> grid_rays_;
  cv::Mat corner_mask_;
  Eigen::Vector3d reference_lumen_ray_ = Eigen::Vector3d::UnitZ();
  // The triangulated rings of finished references, in the world frame.
  std::map<int, std::vector<FoldObservation>> refined_;
  // The current reference's triangulated rings (nullopt per label when too little parallax).
  std::map<int, FoldObservation> RefinedObservations() const;

  std::map<int, std::vector<FoldObservation>> observations_;
  std::vector<TrajectoryPoint> trajectory_;
  // Raw Omegas against the current reference: (timestamp, rotation vector, translation).
  struct RawPose { double t_s; Eigen::Vector3d rotation; Eigen::Vector3d translation; };
  std::vector<RawPose> raw_poses_;
  Eigen::Isometry3d SmoothedPose(double t_s) const;
};

std::map<int, FoldObservation> BamReconstructor::RefinedObservations() const {
  std::map<int, FoldObservation> out;
  if (!options_.triangulate_depth) return out;
  for (const auto& [label, samples] : triangulated_) {
    const auto it = reference_folds_.find(label);
    if (it == reference_folds_.end()) continue;
    const FoldContour& ref = it->second;
    const size_t n = ref.points_cam_mm.size();
    std::vector<double> depth(n, 0.0);
    std::vector<bool> valid(n, false);
    int refined = 0;
    for (size_t i = 0; i < n; ++i) {
      const auto& s = samples.per_point[i];
      double total = 0.0;
      for (const auto& [d, w] : s) total += w;
      if (total < options_.min_triangulation_weight) continue;
      depth[i] = WeightedMedian(s);
      valid[i] = true;
      ++refined;
    }
    if (refined < static_cast<int>(n) / 2) continue;  // mostly too little parallax
    SmoothAlongContour(ref.closed, options_.triangulation_smoothing_fraction, 4, &depth, &valid);
    FoldObservation o;
    o.frame_index = reference_index_;
    o.closed = ref.closed;
    o.lumen_axis_world = world_from_ref_.linear() * reference_lumen_ray_;
    o.camera_centre_world = world_from_ref_.translation();
    for (size_t i = 0; i < n; ++i) {
      if (!valid[i]) continue;
      o.points_world_mm.push_back(world_from_ref_ * (ref.points_cam_mm[i].normalized() * depth[i]));
    }
    out[label] = std::move(o);
  }
  return out;
}

Eigen::Isometry3d BamReconstructor::SmoothedPose(double t_s) const {
  // Straight-line least squares over the last K raw poses, the reference itself (identity at its
  // own time) included as a sample while fewer than K targets exist.
  const int k = options_.pose_smoothing_frames;
  std::vector<RawPose> window(raw_poses_.end() - std::min<size_t>(raw_poses_.size(), k), raw_poses_.end());
  if (window.size() < 2) {
    const RawPose& p = raw_poses_.back();
    return MakeIsometry(p.rotation, p.translation);
  }
  double st = 0, stt = 0;
  Eigen::Matrix<double, 6, 1> sy = Eigen::Matrix<double, 6, 1>::Zero(), sty = sy;
  for (const auto& p : window) {
    Eigen::Matrix<double, 6, 1> y;
    y << p.rotation, p.translation;
    const double t = p.t_s - t_s;
    st += t; stt += t * t; sy += y; sty += t * y;
  }
  const double n = static_cast<double>(window.size());
  const double det = n * stt - st * st;
  Eigen::Matrix<double, 6, 1> value = sy / n;
  if (std::abs(det) > 1e-12) value = (stt * sy - st * sty) / det;  // intercept at t_s
  return MakeIsometry(value.head<3>(), value.tail<3>());
}

absl::StatusOr<MotionEstimate> BamReconstructor::TrackMotion(const Points3d& q, const Points3d& p,
                                                             const absl::StatusOr<MotionEstimate>& start) const {
  Points3d ref_rays, target_rays;
  tracks_.Rays(camera_, &ref_rays, &target_rays);
  if (static_cast<int>(ref_rays.size()) < options_.track_epipolar.min_points)
    return absl::FailedPreconditionError("too few feature tracks");
  if (static_cast<int>(q.size()) < options_.motion.min_correspondences)
    return absl::FailedPreconditionError("too few correspondences for the translation");
  // Candidates (unit translation): the 3D-3D Omega refined on the tracks, the tracks' own
  // RANSAC model; the one with the least MSAC cost of the tracks' epipolar errors wins.
  std::vector<Eigen::Isometry3d> candidates;
  if (options_.track_refine_3d3d && start.ok())
    candidates.push_back(RefineEpipolarMotion(ref_rays, target_rays, start->ref_from_target, options_.track_epipolar));
  if (options_.track_ransac) {
    if (auto epi = EstimateEpipolarMotion(ref_rays, target_rays, options_.track_epipolar); epi.ok())
      candidates.push_back(epi->ref_from_target_unit);
  }
  if (candidates.empty()) return absl::FailedPreconditionError("no motion from the feature tracks");
  const double thr2 = options_.track_epipolar.refine_inlier_rad * options_.track_epipolar.refine_inlier_rad;
  double best_cost = std::numeric_limits<double>::infinity();
  Eigen::Isometry3d best = Eigen::Isometry3d::Identity();
  int inliers = 0;
  for (const auto& c : candidates) {
    double cost = 0.0;
    int in = 0;
    for (size_t i = 0; i < ref_rays.size(); ++i) {
      const double e = EpipolarAngleError(ref_rays[i], target_rays[i], c);
      if (e * e < thr2) ++in;
      cost += std::min(e * e, thr2);
    }
    if (cost < best_cost) { best_cost = cost; best = c; inliers = in; }
  }
  const Eigen::Matrix3d rotation = best.linear();
  std::optional<Eigen::Vector3d> direction;
  if (options_.track_translation_direction) direction = best.translation().normalized();
  // Translation from the brightness depth under this rotation: residuals d_i = q_i - R p_i; a
  // median start, inliers within the 3D-3D threshold, their mean.
  const size_t n = q.size();
  std::vector<Eigen::Vector3d> d(n);
  std::vector<double> depths(n);
  for (size_t i = 0; i < n; ++i) {
    d[i] = q[i] - rotation * p[i];
    depths[i] = q[i].norm();
  }
  const double threshold = options_.motion.inlier_fraction_of_depth * Median(depths);
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  if (direction) {
    std::vector<double> s(n);
    for (size_t i = 0; i < n; ++i) s[i] = direction->dot(d[i]);
    t = Median(s) * *direction;
  } else {
    for (int k = 0; k < 3; ++k) {
      std::vector<double> c(n);
      for (size_t i = 0; i < n; ++i) c[i] = d[i][k];
      t[k] = Median(c);
    }
  }
  double sum2 = 0.0;
  int used = 0;
  for (int round = 0; round < 3; ++round) {
    Eigen::Vector3d acc = Eigen::Vector3d::Zero();
    double along = 0.0;
    used = 0;
    sum2 = 0.0;
    for (size_t i = 0; i < n; ++i) {
      const double r2 = (d[i] - t).squaredNorm();
      if (r2 > threshold * threshold) continue;
      acc += d[i];
      if (direction) along += direction->dot(d[i]);
      sum2 += r2;
      ++used;
    }
    if (used < options_.motion.min_correspondences) break;
    t = direction ? (along / used) * *direction : Eigen::Vector3d(acc / used);
  }
  if (used < options_.motion.min_correspondences)
    return absl::FailedPreconditionError("too few inliers for the translation");
  MotionEstimate m;
  m.ref_from_target.linear() = rotation;
  m.ref_from_target.translation() = t;
  m.inliers = inliers;
  m.correspondences = static_cast<int>(ref_rays.size());
  double all2 = 0.0;
  for (size_t i = 0; i < n; ++i) all2 += (d[i] - t).squaredNorm();
  m.rms_residual = std::sqrt(all2 / n);
  return m;
}

void BamReconstructor::MakeReference(const FrameFolds& folds, FrameResult* r) {
  // The previous reference's triangulated rings are final.
  for (auto& [label, o] : RefinedObservations()) refined_[label].push_back(std::move(o));
  triangulated_.clear();
  std::vector<LabelledContour2d> contours;
  for (const auto& c : r->contours) contours.push_back({c.label, c.points_px});
  const auto labels = registry_.SetReference(r->index, std::move(contours));
  reference_folds_.clear();
  for (size_t i = 0; i < r->contours.size(); ++i) {
    r->contours[i].label = labels[i];
    reference_folds_[labels[i]] = r->contours[i];
    triangulated_[labels[i]].per_point.resize(r->contours[i].points_px.size());
  }
  reference_lumen_ray_ = folds.lumen_ray;
  reference_gray_ = folds.gray.clone();
  if (options_.epipolar_corners > 0) {
    // The epipolar points of this reference: its corners (the flow is surest where the texture
    // varies in two directions), inside the valid image and away from specular highlights.
    const int min_side = std::min(camera_.width_px(), camera_.height_px());
    if (corner_mask_.empty()) {
      const int border = std::max(1, static_cast<int>(std::lround(0.03 * min_side)));
      cv::erode(valid_mask_, corner_mask_,
                cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * border + 1, 2 * border + 1)));
    }
    cv::Mat mask = corner_mask_.clone(), bright;
    cv::threshold(reference_gray_, bright, 249, 255, cv::THRESH_BINARY);
    cv::dilate(bright, bright, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(7, 7)));
    mask.setTo(0, bright);
    std::vector<cv::Point2f> corners;
    cv::goodFeaturesToTrack(reference_gray_, corners, options_.epipolar_corners, 0.01,
                            std::max(2.0, options_.epipolar_grid_fraction * min_side), mask);
    grid_px_.clear();
    grid_rays_.clear();
    for (const auto& c : corners) {
      const Eigen::Vector2d px(c.x, c.y);
      const auto ray = camera_.Unproject(px);
      if (!ray) continue;
      grid_px_.push_back(px);
      grid_rays_.push_back(*ray);
    }
  }
  if (options_.use_track_motion) tracks_.Reset(reference_gray_, valid_mask_);
  reference_lumen_px_ = folds.lumen.centre_px;
  reference_index_ = r->index;
  world_from_ref_ = r->world_from_frame;
  has_reference_ = true;
  best_.Reset();
  last_epipolar_unit_.reset();
  epipolar_registered_ = false;
  last_flow_.release();
  raw_poses_.clear();
  raw_poses_.push_back({r->timestamp_s, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()});
  r->status = FrameStatus::kReference;
  r->reference_index = r->index;
  r->ref_from_frame = Eigen::Isometry3d::Identity();
  for (auto& c : r->contours) c.points_ref_mm = c.points_cam_mm;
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
    observations_[c.label].push_back(std::move(o));
  }
}

absl::StatusOr<FrameResult> BamReconstructor::ProcessFrame(const FrameInput& frame) {
  if (last_index_ && frame.index <= *last_index_)
    return absl::InvalidArgumentError(absl::StrCat("frame index ", frame.index, " out of order"));
  const auto t_total = Clock::now();
  auto folds = ReconstructFrameFolds(frame.image, camera_, valid_mask_, light_, options_.frame);
  if (!folds.ok()) return folds.status();
  last_index_ = frame.index;
  if (options_.use_track_motion && has_reference_ && !folds->gray.empty()) {
    const auto t_track = Clock::now();
    tracks_.Track(folds->gray);  // every frame, so that each step stays small
    folds->timings.push_back({"tracks", MsSince(t_track)});
  }

  FrameResult r = FrameResultHeader(frame, *folds, light_);
  r.reference_index = reference_index_;
  auto finish = [&]() -> absl::StatusOr<FrameResult> {
    r.best_omega_index = best_.frame_index;
    r.best_ref_from_frame = best_.ref_from_target;
    r.best_omega_residual_mm = best_.rms_residual;
    r.timings.push_back({"total", MsSince(t_total)});
    return r;
  };
  if (folds->status != FrameStatus::kOk) return finish();
  r.contours = std::move(folds->contours);

  if (!has_reference_) {
    // The session's first reference: the world frame.
    r.has_pose = true;
    r.world_from_frame = Eigen::Isometry3d::Identity();
    MakeReference(*folds, &r);
    for (auto& c : r.contours) c.points_world_mm = c.points_cam_mm;
    Record(r, folds->lumen_ray);
    return finish();
  }

  // Flow from the reference, labels, correspondences.
  auto t0 = Clock::now();
  auto flow = ComputeFlow(reference_gray_, folds->gray, options_.flow,
                          options_.chain_flow ? last_flow_ : cv::Mat(), &flow_workspace_);
  r.timings.push_back({"flow", MsSince(t0)});
  if (!flow.ok()) return flow.status();
  if (options_.chain_flow) last_flow_ = *flow;

  t0 = Clock::now();
  const int min_side = std::min(camera_.width_px(), camera_.height_px());
  std::vector<std::vector<Eigen::Vector2d>> target_px;
  for (const auto& c : r.contours) target_px.push_back(c.points_px);
  const auto labels = registry_.Assign(frame.index, target_px, *flow, min_side);
  for (size_t i = 0; i < r.contours.size(); ++i) r.contours[i].label = labels[i];
  r.timings.push_back({"registry", MsSince(t0)});

  t0 = Clock::now();
  Points3d q, p, rays;
  int common = 0;
  CorrespondenceOptions corr;
  corr.max_distance_px = options_.correspondence_distance_fraction * min_side;
  corr.flow_offset_px = options_.flow_offset_fraction * min_side;
  corr.lumen_px = reference_lumen_px_;
  for (const auto& c : r.contours) {
    const auto it = reference_folds_.find(c.label);
    if (it == reference_folds_.end()) continue;
    ++common;
    const FoldContour& ref = it->second;
    std::vector<bool> sampled(ref.points_px.size(), false);
    for (size_t i = 0; i < sampled.size(); i += options_.correspondence_stride) sampled[i] = true;
    FoldCorrespondences(ref.points_px, ref.points_cam_mm, sampled,
                        c.points_px, c.points_cam_mm, std::vector<bool>(c.points_px.size(), true),
                        *flow, corr, &q, &p, &camera_, &rays);
  }
  // The 3D-3D Omega (Eq. 10-11), computed when needed: the motion itself without the epipolar
  // motion, else a start or the fallback.
  std::optional<absl::StatusOr<MotionEstimate>> motion_3d3d;
  auto omega_3d3d = [&]() -> const absl::StatusOr<MotionEstimate>& {
    if (!motion_3d3d) {
      motion_3d3d = common > 0 ? EstimateMotion(q, p, options_.motion, rng_, &rays)
                               : absl::StatusOr<MotionEstimate>(
                                     absl::FailedPreconditionError("no fold in common with the reference"));
    }
    return *motion_3d3d;
  };
  absl::StatusOr<MotionEstimate> motion = absl::FailedPreconditionError("no motion");
  if (!options_.use_epipolar_motion || options_.use_track_motion) motion = omega_3d3d();
  // Epipolar motion from the flow rays of the reference contours and a grid.
  struct ContourRay { int label; int point; Eigen::Vector3d ref_ray, target_ray; };
  std::vector<ContourRay> contour_rays;
  bool epipolar_used = false;
  bool tracks_used = false;
  // The epipolar motion, which had registered frames against this reference, failed for another
  // reason than too little parallax (BamOptions::new_reference_when_tracking_lost).
  bool epipolar_lost = false;
  std::string epipolar_failure;  // why the epipolar motion was not used (the frame's message)
  if (options_.use_track_motion) {
    auto m = TrackMotion(q, p, motion);
    if (m.ok()) {
      motion = *m;
      tracks_used = true;
    }
  } else if (options_.use_epipolar_motion) {
    Points3d ref_rays, target_rays;
    for (const auto& [label, ref] : reference_folds_) {
      for (size_t i = 0; i < ref.points_px.size(); i += options_.epipolar_contour_stride) {
        const auto t_ray = camera_.Unproject(ref.points_px[i] + FlowAt(*flow, ref.points_px[i]));
        if (!t_ray) continue;
        contour_rays.push_back({label, static_cast<int>(i), ref.points_cam_mm[i].normalized(), *t_ray});
        if (!options_.epipolar_from_contours) continue;
        ref_rays.push_back(contour_rays.back().ref_ray);
        target_rays.push_back(*t_ray);
      }
    }
    for (size_t g = 0; g < grid_px_.size(); ++g) {
      const auto t_ray = camera_.Unproject(grid_px_[g] + FlowAt(*flow, grid_px_[g]));
      if (!t_ray) continue;
      ref_rays.push_back(grid_rays_[g]);
      target_rays.push_back(*t_ray);
    }
    absl::StatusOr<EpipolarMotion> epi = absl::FailedPreconditionError("no start pose");
    if (options_.epipolar_warm_start) {
      std::vector<Eigen::Isometry3d> starts;
      if (last_epipolar_unit_) starts.push_back(*last_epipolar_unit_);
      if (!last_epipolar_unit_ || options_.epipolar_3d3d_start) {
        if (const auto& m3 = omega_3d3d(); m3.ok()) starts.push_back(m3->ref_from_target);
      }
      if (options_.epipolar_lumen_start == 2 || (options_.epipolar_lumen_start == 1 && !last_epipolar_unit_)) {
        // No rotation, translation towards the reference's lumen.
        Eigen::Isometry3d lumen = Eigen::Isometry3d::Identity();
        lumen.translation() = reference_lumen_ray_.normalized();
        starts.push_back(lumen);
      }
      // The previous frame's motion is close (one frame's step): no wide stage for it alone.
      EpipolarOptions warm = options_.epipolar;
      if (starts.size() == 1 && last_epipolar_unit_ && !options_.epipolar_warm_wide) warm.start_inlier_factor = 1.0;
      if (!starts.empty()) epi = RefineEpipolarFromStarts(ref_rays, target_rays, starts, warm);
    }
    // The RANSAC when there was no start, or the starts found too few inliers; not when the
    // parallax is too small (the rays' property: the RANSAC would fail the same way, after
    // 70-200 ms).
    if (!epi.ok() && epi.status().code() != absl::StatusCode::kOutOfRange)
      epi = EstimateEpipolarMotion(ref_rays, target_rays, options_.epipolar);
    // Lost unless it works (cleared below) or there was too little parallax.
    epipolar_lost = epipolar_registered_ && (epi.ok() || epi.status().code() != absl::StatusCode::kOutOfRange);
    if (!epi.ok()) epipolar_failure = std::string(epi.status().message());
    if (epi.ok()) {
      epipolar_failure = "too few contour points for the translation's length";
      last_epipolar_unit_ = epi->ref_from_target_unit;
      if (!options_.epipolar_from_contours) {
        // The contour rays did not enter the fit: their inliers under it, first in the mask.
        Points3d contour_ref, contour_target;
        for (const auto& c : contour_rays) {
          contour_ref.push_back(c.ref_ray);
          contour_target.push_back(c.target_ray);
        }
        std::vector<bool> mask = EpipolarInliers(contour_ref, contour_target, epi->ref_from_target_unit, options_.epipolar);
        mask.insert(mask.end(), epi->inlier_mask.begin(), epi->inlier_mask.end());
        epi->inlier_mask = std::move(mask);
      }
      // Scale: weighted median ratio of the brightness distance to the unit-baseline
      // triangulation (BamOptions::scale_parallax_exponent, scale_from_matched_contours).
      // (ratio, weight) on the flow rays and on the matched contour rays.
      std::vector<std::pair<double, double>> flow_ratios, matched_ratios;
      auto add_ratio = [&](const Eigen::Vector3d& ref_mm, double unit_depth, double parallax,
                           std::vector<std::pair<double, double>>* ratios) {
        if (unit_depth <= 0.0 || parallax < options_.min_triangulation_parallax_rad) return;
        ratios->emplace_back(ref_mm.norm() / unit_depth, std::pow(parallax, options_.scale_parallax_exponent));
      };
      std::vector<double> unit_depth(contour_rays.size(), 0.0), parallax(contour_rays.size(), 0.0);
      for (size_t k = 0; k < contour_rays.size(); ++k) {
        if (!epi->inlier_mask[k]) continue;
        const auto& c = contour_rays[k];
        unit_depth[k] = TriangulateAlongReferenceRay(c.ref_ray, c.target_ray, epi->ref_from_target_unit, &parallax[k]);
        add_ratio(reference_folds_.at(c.label).points_cam_mm[c.point], unit_depth[k], parallax[k], &flow_ratios);
      }
      if (options_.scale_from_matched_contours) {
        // The 3D-3D correspondences' rays: the reference point's and its matched target point's.
        Points3d ref_rays_matched, target_rays_matched;
        for (size_t i = 0; i < q.size(); ++i) {
          ref_rays_matched.push_back(q[i].normalized());
          target_rays_matched.push_back(p[i].normalized());
        }
        const std::vector<bool> inliers =
            EpipolarInliers(ref_rays_matched, target_rays_matched, epi->ref_from_target_unit, options_.epipolar);
        for (size_t i = 0; i < q.size(); ++i) {
          if (!inliers[i]) continue;
          double pair_parallax = 0.0;
          const double d = TriangulateAlongReferenceRay(ref_rays_matched[i], target_rays_matched[i],
                                                        epi->ref_from_target_unit, &pair_parallax);
          add_ratio(q[i], d, pair_parallax, &matched_ratios);
        }
      }
      // The flow rays where too few contour points matched.
      std::vector<std::pair<double, double>>& ratios =
          static_cast<int>(matched_ratios.size()) >= options_.epipolar.min_points ? matched_ratios : flow_ratios;
      if (static_cast<int>(ratios.size()) >= options_.epipolar.min_points) {
        const double scale = WeightedMedian(std::move(ratios));
        MotionEstimate m;
        m.ref_from_target = epi->ref_from_target_unit;
        m.ref_from_target.translation() *= scale;
        m.inliers = epi->inliers;
        m.correspondences = static_cast<int>(ref_rays.size());
        // Residual (Eq. 12): the 3D-3D residual of the same-label points under this motion.
        double sum = 0.0;
        for (size_t i = 0; i < q.size(); ++i) sum += (q[i] - m.ref_from_target * p[i]).squaredNorm();
        m.rms_residual = q.empty() ? 0.0 : std::sqrt(sum / q.size());
        motion = m;
        epipolar_used = true;
        epipolar_lost = false;
        epipolar_registered_ = true;
        if (options_.triangulate_depth) {
          for (size_t k = 0; k < contour_rays.size(); ++k) {
            if (unit_depth[k] <= 0.0 || parallax[k] < options_.min_triangulation_parallax_rad) continue;
            const auto& c = contour_rays[k];
            triangulated_[c.label].per_point[c.point].emplace_back(scale * unit_depth[k], parallax[k] * parallax[k]);
          }
        }
      }
    }
  }
  if (!epipolar_used && !tracks_used) motion = omega_3d3d();
  r.timings.push_back({"motion", MsSince(t0)});
  if (!motion.ok()) {
    r.status = FrameStatus::kTrackingLost;
    r.message = std::string(motion.status().message());
    return finish();
  }
  r.has_pose = true;
  raw_poses_.push_back({frame.timestamp_s, RotationVector(motion->ref_from_target.linear()),
                        motion->ref_from_target.translation()});
  r.ref_from_frame = options_.pose_smoothing_frames > 1 ? SmoothedPose(frame.timestamp_s)
                                                         : motion->ref_from_target;
  r.world_from_frame = world_from_ref_ * r.ref_from_frame;
  r.omega_residual_mm = motion->rms_residual;
  r.omega_inliers = motion->inliers;
  best_.Offer(frame.index, *motion);
  for (auto& c : r.contours) {
    c.points_ref_mm = Transform(r.ref_from_frame, c.points_cam_mm);
    c.points_world_mm = Transform(r.world_from_frame, c.points_cam_mm);
  }
  r.status = FrameStatus::kOk;
  r.message = absl::StrCat(common, " of ", reference_folds_.size(), " reference folds in common",
                           tracks_used     ? ", track motion"
                           : epipolar_used ? ", epipolar motion"
                           : epipolar_failure.empty() ? ", 3D-3D motion"
                                                      : absl::StrCat(", 3D-3D motion (epipolar: ", epipolar_failure, ")"),
                           options_.use_track_motion ? absl::StrCat(", ", tracks_.size(), " tracks") : "");

  const double common_fraction =
      reference_folds_.empty() ? 0.0 : static_cast<double>(common) / reference_folds_.size();
  std::vector<double> flow_px;
  for (const auto& [label, ref] : reference_folds_)
    for (const auto& px : ref.points_px) flow_px.push_back(FlowAt(*flow, px).norm());
  double median_flow_px = 0.0;
  if (!flow_px.empty()) {
    std::nth_element(flow_px.begin(), flow_px.begin() + flow_px.size() / 2, flow_px.end());
    median_flow_px = flow_px[flow_px.size() / 2];
  }
  const bool large_flow = median_flow_px > options_.max_reference_flow_fraction * min_side;
  // Record before a possible switch (the observations are in the world frame either way).
  Record(r, folds->lumen_ray);
  const bool lost = options_.new_reference_when_tracking_lost && epipolar_lost;
  if (common_fraction < options_.min_common_label_fraction || large_flow || lost) {
    const size_t previous_folds = reference_folds_.size();
    MakeReference(*folds, &r);  // ref_from_frame becomes the identity; world_from_frame chains
    r.message = absl::StrCat("new reference (", common, " of the previous reference's ",
                             previous_folds, " folds left, median flow ", median_flow_px, " px)");
  }
  return finish();
}

ReconstructionModel BamReconstructor::Model() const {
  ReconstructionModel m;
  m.metric_scale = light_.known;
  m.trajectory = trajectory_;
  // Triangulated (motion-optimised) rings where there was enough parallax, else the fusion of
  // the brightness observations.
  std::map<int, std::vector<FoldObservation>> refined = refined_;
  for (auto& [label, o] : RefinedObservations()) refined[label].push_back(std::move(o));
  const size_t min_obs = std::max<size_t>(
      options_.fusion.min_observations,
      static_cast<size_t>(std::ceil(options_.fusion.min_observation_fraction * trajectory_.size())));
  std::vector<RegisteredFold> kept;
  std::vector<double> residuals;
  for (const auto& [label, obs] : observations_) {
    if (obs.size() < std::min(min_obs, trajectory_.size())) continue;
    const auto it = refined.find(label);
    // The shape tests below compare the observations with their fusion as they are (the planar
    // ring, FusionOptions::planar_rings, moves the points along their rays).
    const std::vector<FoldObservation>& used = it != refined.end() ? it->second : obs;
    RegisteredFold observed;
    RegisteredFold f = FuseFold(label, used, options_.fusion, &observed);
    if (it != refined.end()) {
      // Span and count of the brightness observations the rings were refined with.
      f.first_frame = obs.front().frame_index;
      f.last_frame = obs.front().frame_index;
      for (const auto& o : obs) {
        f.first_frame = std::min(f.first_frame, o.frame_index);
        f.last_frame = std::max(f.last_frame, o.frame_index);
      }
      f.observations = static_cast<int>(obs.size());
    }
    if (f.points_world_mm.size() < 3) continue;
    // Trustworthy rings only: the observations agree on one curve in the world (a ridge is fixed
    // on the wall; an edge of shading or texture moves with the camera and the light), and the
    // ring lies at a roughly constant distance from the lumen axis (a fold around the lumen,
    // not a partial or doubled edge wandering across the wall).
    const RingShape shape = MeasureRing(observed, used);
    if (shape.residual > options_.fusion.max_fusion_residual) continue;
    if (shape.radial_spread > options_.fusion.max_radial_spread) continue;
    kept.push_back(std::move(f));
    residuals.push_back(shape.residual);
  }
  m.folds = DropDoubledRings(std::move(kept), residuals, options_.fusion.max_duplicate_distance_fraction);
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
