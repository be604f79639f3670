#include "core/pipeline/fusion.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "core/common/statistics.h"

namespace haustra {
namespace {

constexpr double kTwoPi = 6.283185307179586;

// Cylindrical coordinates of a fold: the centroid of its observed points, the mean lumen axis
// and two unit vectors across it; azimuths are binned into `bins` equal sectors.
struct RingFrame {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d e1, e2;
  int bins = 1;

  int Bin(const Eigen::Vector3d& p) const {
    const Eigen::Vector3d r = p - centre;
    double azimuth = std::atan2(r.dot(e2), r.dot(e1));
    if (azimuth < 0) azimuth += kTwoPi;
    return std::min(bins - 1, static_cast<int>(azimuth / kTwoPi * bins));
  }
};

// The frame of the observations' points (total: their count, > 0).
RingFrame MakeRingFrame(const std::vector<FoldObservation>& observations, size_t total, int bins) {
  RingFrame frame;
  frame.bins = bins;
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();
  for (const auto& o : observations) {
    axis += o.lumen_axis_world;
    for (const auto& p : o.points_world_mm) frame.centre += p;
  }
  frame.centre /= static_cast<double>(total);
  frame.axis = axis.norm() > 1e-12 ? axis.normalized() : Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d helper =
      std::abs(frame.axis.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  frame.e1 = frame.axis.cross(helper).normalized();
  frame.e2 = frame.axis.cross(frame.e1);
  return frame;
}

// Per azimuth bin seen by at least min_observations observations: the component-wise median over
// the observations of each observation's mean point in the bin. bin_ids: the bins kept, in order.
Points3d BinnedMedians(const std::vector<FoldObservation>& observations, const RingFrame& frame,
                       size_t min_observations, std::vector<int>* bin_ids) {
  std::vector<std::vector<Eigen::Vector3d>> per_bin(frame.bins);
  for (const auto& o : observations) {
    std::vector<Eigen::Vector3d> sum(frame.bins, Eigen::Vector3d::Zero());
    std::vector<int> count(frame.bins, 0);
    for (const auto& p : o.points_world_mm) {
      const int b = frame.Bin(p);
      sum[b] += p;
      ++count[b];
    }
    for (int b = 0; b < frame.bins; ++b)
      if (count[b] > 0) per_bin[b].push_back(sum[b] / count[b]);
  }
  Points3d out;
  for (int b = 0; b < frame.bins; ++b) {
    const auto& means = per_bin[b];
    if (means.size() < min_observations) continue;
    bin_ids->push_back(b);
    Eigen::Vector3d median;
    for (int k = 0; k < 3; ++k) {
      std::vector<double> component;
      component.reserve(means.size());
      for (const auto& p : means) component.push_back(p[k]);
      median[k] = Median(std::move(component));
    }
    out.push_back(median);
  }
  return out;
}

// Smoothing over neighbouring covered bins, of each point's distance from the axis and its
// position along it, at its own azimuth: the noise of the fused points (mostly the brightness
// depth's, along the rays) is removed without the shrinking of the ring that averaging the
// points themselves gives (a mean over +-theta of a circle's points lies at sin(theta) / theta
// of its radius). No smoothing across a gap in azimuth; a closed ring wraps around.
void SmoothRing(const RingFrame& frame, const std::vector<int>& bin_ids, bool closed, int half_bins,
                Points3d* points) {
  const int m = static_cast<int>(points->size());
  if (!(half_bins > 0 && m > 2 * half_bins + 1)) return;
  std::vector<double> azimuth(m), radius(m), height(m);
  for (int i = 0; i < m; ++i) {
    const Eigen::Vector3d r = (*points)[i] - frame.centre;
    const double x = r.dot(frame.e1), y = r.dot(frame.e2);
    azimuth[i] = std::atan2(y, x);
    radius[i] = std::hypot(x, y);
    height[i] = r.dot(frame.axis);
  }
  Points3d smoothed(m);
  for (int i = 0; i < m; ++i) {
    double sum_radius = 0.0, sum_height = 0.0;
    int count = 0;
    for (int k = -half_bins; k <= half_bins; ++k) {
      int j = i + k;
      if (closed) {
        j = (j % m + m) % m;
      } else if (j < 0 || j >= m) {
        continue;
      }
      int gap = std::abs(bin_ids[j] - bin_ids[i]);
      gap = std::min(gap, frame.bins - gap);
      if (gap > half_bins) continue;
      sum_radius += radius[j];
      sum_height += height[j];
      ++count;
    }
    const double r = sum_radius / count, h = sum_height / count;
    smoothed[i] = frame.centre + h * frame.axis +
                  r * (std::cos(azimuth[i]) * frame.e1 + std::sin(azimuth[i]) * frame.e2);
  }
  *points = std::move(smoothed);
}

// Each point moved along its ray from the observing cameras (their mean centre) onto the plane
// through the points' median height, perpendicular to the lumen axis: the image position of the
// ridge is kept, its distance (the brightness depth's error, which differs around a ring with
// the wall's slant and the light) becomes the plane's. A ray along the plane is left as it is.
void LayOnPlane(const std::vector<FoldObservation>& observations, const RingFrame& frame, Points3d* points) {
  Eigen::Vector3d camera = Eigen::Vector3d::Zero();
  for (const auto& o : observations) camera += o.camera_centre_world;
  camera /= static_cast<double>(observations.size());
  std::vector<double> heights;
  for (const auto& p : *points) heights.push_back((p - frame.centre).dot(frame.axis));
  const Eigen::Vector3d on_plane = frame.centre + Median(heights) * frame.axis;
  for (auto& p : *points) {
    const Eigen::Vector3d ray = p - camera;
    const double denom = ray.dot(frame.axis);
    if (denom < 1e-9 * ray.norm()) continue;
    p = camera + ((on_plane - camera).dot(frame.axis) / denom) * ray;
  }
}

// The span, count and closedness of the observations, and their number of points.
size_t DescribeObservations(const std::vector<FoldObservation>& observations, RegisteredFold* fold,
                            bool* any_closed) {
  size_t total = 0;
  fold->first_frame = observations.front().frame_index;
  fold->last_frame = observations.front().frame_index;
  *any_closed = false;
  for (const auto& o : observations) {
    total += o.points_world_mm.size();
    fold->first_frame = std::min(fold->first_frame, o.frame_index);
    fold->last_frame = std::max(fold->last_frame, o.frame_index);
    *any_closed = *any_closed || o.closed;
  }
  fold->observations = static_cast<int>(observations.size());
  return total;
}

// Median distance of a's points to b's nearest points, relative to b_mean_radius (b's mean
// distance from its centroid, RingSphere::mean_radius).
double RelativeDistance(const Points3d& a, const Points3d& b, double b_mean_radius) {
  if (a.empty() || b.size() < 3 || !(b_mean_radius > 1e-12)) {
    return std::numeric_limits<double>::infinity();
  }
  std::vector<double> dist;
  dist.reserve(a.size());
  for (const auto& q : a) {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& p : b) best = std::min(best, (q - p).squaredNorm());
    dist.push_back(std::sqrt(best));
  }
  return Median(std::move(dist)) / b_mean_radius;
}

}  // namespace

RingSphere RingSphere::Of(const Points3d& ring) {
  RingSphere out;
  if (ring.empty()) return out;
  for (const auto& p : ring) out.centre += p;
  out.centre /= static_cast<double>(ring.size());
  double sum = 0.0;
  for (const auto& p : ring) {
    const double r = (p - out.centre).norm();
    out.max_radius = std::max(out.max_radius, r);
    sum += r;
  }
  out.mean_radius = sum / static_cast<double>(ring.size());
  return out;
}

bool Doubles(const Points3d& a, const RingSphere& sphere_a, const Points3d& b,
             const RingSphere& sphere_b, double max_fraction) {
  if (!(max_fraction > 0.0) || a.empty() || b.size() < 3) return false;
  // Every point of a is at least this far from every point of b.
  const double gap = (sphere_a.centre - sphere_b.centre).norm() - sphere_a.max_radius - sphere_b.max_radius;
  if (gap >= max_fraction * sphere_b.mean_radius) return false;
  return RelativeDistance(a, b, sphere_b.mean_radius) < max_fraction;
}

absl::Status FusionOptions::Validate() const {
  if (azimuth_bins < 8) return absl::InvalidArgumentError("azimuth_bins must be >= 8");
  if (!(closed_coverage > 0.0 && closed_coverage <= 1.0))
    return absl::InvalidArgumentError("closed_coverage must be in (0, 1]");
  if (!(min_bin_observation_fraction >= 0.0 && min_bin_observation_fraction <= 1.0))
    return absl::InvalidArgumentError("min_bin_observation_fraction must be in [0, 1]");
  if (smoothing_half_bins < 0) return absl::InvalidArgumentError("smoothing_half_bins must be >= 0");
  if (min_observations < 1) return absl::InvalidArgumentError("min_observations must be >= 1");
  if (observation_window_frames < 1) return absl::InvalidArgumentError("observation_window_frames must be >= 1");
  if (!(min_coverage >= 0.0 && min_coverage <= 1.0)) return absl::InvalidArgumentError("min_coverage must be in [0, 1]");
  if (!(min_observation_fraction >= 0.0 && min_observation_fraction <= 1.0))
    return absl::InvalidArgumentError("min_observation_fraction must be in [0, 1]");
  if (!(max_fusion_residual > 0.0)) return absl::InvalidArgumentError("max_fusion_residual must be > 0");
  if (!(max_radial_spread > 0.0)) return absl::InvalidArgumentError("max_radial_spread must be > 0");
  if (!(max_duplicate_distance_fraction >= 0.0))
    return absl::InvalidArgumentError("max_duplicate_distance_fraction must be >= 0");
  if (max_kept_observations < 8) return absl::InvalidArgumentError("max_kept_observations must be >= 8");
  if (retire_after_frames < 1) return absl::InvalidArgumentError("retire_after_frames must be >= 1");
  if (revisit_check_observations < 1)
    return absl::InvalidArgumentError("revisit_check_observations must be >= 1");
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
  bool any_closed = false;
  const size_t total = DescribeObservations(observations, &fold, &any_closed);
  if (total == 0) return unplanar();
  const RingFrame frame = MakeRingFrame(observations, total, options.azimuth_bins);
  const size_t min_observations = std::max<size_t>(
      1, static_cast<size_t>(std::ceil(options.min_bin_observation_fraction * observations.size())));
  std::vector<int> bin_ids;
  fold.points_world_mm = BinnedMedians(observations, frame, min_observations, &bin_ids);
  const int covered = static_cast<int>(bin_ids.size());
  fold.closed = any_closed && covered >= options.closed_coverage * frame.bins;
  if (covered < options.min_coverage * frame.bins) {
    fold.points_world_mm.clear();  // too short an arc: not part of the model
    return unplanar();
  }
  if (!options.planar_rings) {
    SmoothRing(frame, bin_ids, fold.closed, options.smoothing_half_bins, &fold.points_world_mm);
    fold.circumference_mm = PolylineLength(fold.points_world_mm, fold.closed);
    return unplanar();
  }
  if (as_observed != nullptr) {
    *as_observed = fold;
    SmoothRing(frame, bin_ids, fold.closed, options.smoothing_half_bins, &as_observed->points_world_mm);
    as_observed->circumference_mm = PolylineLength(as_observed->points_world_mm, as_observed->closed);
  }
  if (!fold.points_world_mm.empty()) LayOnPlane(observations, frame, &fold.points_world_mm);
  SmoothRing(frame, bin_ids, fold.closed, options.smoothing_half_bins, &fold.points_world_mm);
  fold.circumference_mm = PolylineLength(fold.points_world_mm, fold.closed);
  return fold;
}

RingShape MeasureRing(const RegisteredFold& fold, const std::vector<FoldObservation>& observations) {
  RingShape out;
  const auto& ring = fold.points_world_mm;
  if (ring.size() < 3) return out;
  Eigen::Vector3d axis = Eigen::Vector3d::Zero(), centre = Eigen::Vector3d::Zero();
  for (const auto& o : observations) axis += o.lumen_axis_world;
  axis = axis.norm() > 1e-12 ? axis.normalized() : Eigen::Vector3d::UnitZ();
  for (const auto& p : ring) centre += p;
  centre /= static_cast<double>(ring.size());
  // The distance from the axis as a function of the azimuth about it, r(phi), and, for a closed
  // ring, its fit by the harmonics up to kLobes: a haustral fold's three lobes are in the fit, a
  // chain that hops between two folds is not (an open arc's spread is about its mean: a fit of
  // 7 terms follows any arc).
  constexpr int kLobes = 3;
  const Eigen::Vector3d u = axis.unitOrthogonal(), w = axis.cross(u);
  const int n = static_cast<int>(ring.size());
  Eigen::MatrixXd basis(n, 1 + 2 * kLobes);
  Eigen::VectorXd radius(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d v = ring[i] - centre;
    const Eigen::Vector3d across = v - v.dot(axis) * axis;
    radius(i) = across.norm();
    const double phi = std::atan2(across.dot(w), across.dot(u));
    basis(i, 0) = 1.0;
    for (int k = 1; k <= kLobes; ++k) {
      basis(i, 2 * k - 1) = std::cos(k * phi);
      basis(i, 2 * k) = std::sin(k * phi);
    }
  }
  const double mean = radius.mean();
  if (!(mean > 1e-12)) return out;
  Eigen::VectorXd misfit = radius.array() - mean;
  if (fold.closed && n >= 3 * (1 + 2 * kLobes)) {
    misfit = radius - basis * basis.colPivHouseholderQr().solve(radius);
  }
  out.radial_spread = std::sqrt(misfit.squaredNorm() / n) / mean;
  // Each observed point's distance to the ring across its viewing ray: along the ray lies the
  // brightness depth's error, which the fusion's median absorbs; across it, where the ridge is
  // seen, which an edge of shading moves with the light. For a point q with unit ray r and a
  // ring point p, |d|^2 - (d.r)^2 with d = q - p expands to |q|^2 + |p|^2 - 2 p.q - (q.r - p.r)^2:
  // the dot products of every pair come from two matrix products per observation (the ring about
  // its centroid keeps the terms small), and each point takes the least over the ring.
  Eigen::Matrix<double, Eigen::Dynamic, 3> ring_m(n, 3);
  for (int i = 0; i < n; ++i) ring_m.row(i) = (ring[i] - centre).transpose();
  const Eigen::ArrayXd ring_sq = ring_m.rowwise().squaredNorm().array();
  std::vector<double> distance;
  Eigen::Matrix<double, 3, Eigen::Dynamic> q_m, r_m;
  Eigen::MatrixXd pq, pr;
  for (const auto& o : observations) {
    const int m = static_cast<int>(o.points_world_mm.size());
    if (m == 0) continue;
    q_m.resize(3, m);
    r_m.resize(3, m);
    for (int j = 0; j < m; ++j) {
      const Eigen::Vector3d& q = o.points_world_mm[j];
      q_m.col(j) = q - centre;
      r_m.col(j) = (q - o.camera_centre_world).normalized();
    }
    pq.noalias() = ring_m * q_m;
    pr.noalias() = ring_m * r_m;
    for (int j = 0; j < m; ++j) {
      const double qr = q_m.col(j).dot(r_m.col(j));
      const double best =
          (ring_sq - 2.0 * pq.col(j).array() - (qr - pr.col(j).array()).square()).minCoeff() +
          q_m.col(j).squaredNorm();
      distance.push_back(std::sqrt(std::max(0.0, best)));
    }
  }
  if (!distance.empty()) out.residual = Median(std::move(distance)) / mean;
  return out;
}

bool StrongerRing(const RegisteredFold& a, double residual_a, const RegisteredFold& b,
                  double residual_b) {
  if (a.closed != b.closed) return a.closed;
  if (a.observations != b.observations) return a.observations > b.observations;
  return residual_a < residual_b;
}

std::vector<RegisteredFold> DropDoubledRings(std::vector<RegisteredFold> folds,
                                             const std::vector<double>& residuals,
                                             double max_distance_fraction, size_t settled) {
  std::vector<size_t> order(folds.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  auto residual = [&](size_t i) { return i < residuals.size() ? residuals[i] : 0.0; };
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return StrongerRing(folds[a], residual(a), folds[b], residual(b));
  });
  std::vector<RingSphere> spheres;
  spheres.reserve(folds.size());
  for (const RegisteredFold& f : folds) spheres.push_back(RingSphere::Of(f.points_world_mm));
  std::vector<size_t> kept;
  for (size_t i : order) {
    bool doubled = false;
    for (size_t k : kept) {
      if (i < settled && k < settled) continue;
      if (Doubles(folds[i].points_world_mm, spheres[i], folds[k].points_world_mm, spheres[k],
                  max_distance_fraction)) {
        doubled = true;
        break;
      }
    }
    if (!doubled) kept.push_back(i);
  }
  std::vector<RegisteredFold> out;
  out.reserve(kept.size());
  for (size_t k : kept) out.push_back(std::move(folds[k]));
  std::sort(out.begin(), out.end(), [](const RegisteredFold& a, const RegisteredFold& b) { return a.label < b.label; });
  return out;
}

namespace {

// FuseModelRings' count rule: observations a label needs to enter the model.
size_t MinModelObservations(size_t registered_frames, const FusionOptions& options) {
  const size_t needed = std::max<size_t>(
      options.min_observations,
      static_cast<size_t>(std::ceil(options.min_observation_fraction *
                                    std::min<size_t>(registered_frames, options.observation_window_frames))));
  return std::min(needed, registered_frames);
}

// One label's ring and its fusion residual, when its shape passes the model's tests.
std::optional<std::pair<RegisteredFold, double>> FuseModelRing(
    int label, const std::vector<FoldObservation>& observations, const FusionOptions& options) {
  // The shape tests compare the observations with their fusion as observed (the planar ring
  // moves the points along their rays).
  RegisteredFold observed;
  RegisteredFold fold = FuseFold(label, observations, options, &observed);
  if (fold.points_world_mm.size() < 3) return std::nullopt;
  // Trustworthy rings only: the observations agree on one curve in the world, and the ring
  // lies at a roughly constant distance from the lumen axis.
  const RingShape shape = MeasureRing(observed, observations);
  if (shape.residual > options.max_fusion_residual) return std::nullopt;
  if (shape.radial_spread > options.max_radial_spread) return std::nullopt;
  return std::make_pair(std::move(fold), shape.residual);
}

}  // namespace

double RingConfidence(double residual, int observations, const FusionOptions& options) {
  const double agreement = std::clamp(1.0 - residual / options.max_fusion_residual, 0.0, 1.0);
  return agreement * (1.0 - std::exp(-static_cast<double>(observations) / 10.0));
}

std::vector<RegisteredFold> FuseModelRings(const std::map<int, std::vector<FoldObservation>>& observations,
                                           size_t registered_frames, const FusionOptions& options) {
  const size_t min_observations = MinModelObservations(registered_frames, options);
  std::vector<RegisteredFold> kept;
  std::vector<double> residuals;
  for (const auto& [label, fold_observations] : observations) {
    if (fold_observations.size() < min_observations) continue;
    auto ring = FuseModelRing(label, fold_observations, options);
    if (!ring) continue;
    ring->first.confidence = RingConfidence(ring->second, ring->first.observations, options);
    kept.push_back(std::move(ring->first));
    residuals.push_back(ring->second);
  }
  return DropDoubledRings(std::move(kept), residuals, options.max_duplicate_distance_fraction);
}

void FoldMap::Add(int label, FoldObservation observation) {
  fused_.erase(label);
  auto [it, inserted] = live_.try_emplace(label);
  History& h = it->second;
  if (inserted) h.first_frame = observation.frame_index;
  h.last_frame = observation.frame_index;
  h.last_registered = registered_;
  h.last.push_back(observation);
  if (h.last.size() > static_cast<size_t>(options_.revisit_check_observations))
    h.last.erase(h.last.begin());
  // Every stride-th observation is kept, so that the sample is spread evenly over the fold's
  // life: the views as the fold is lost (far, small, among its neighbours) come last, and a
  // sample densest in the recent views retired the fold on them.
  if (h.observations++ % h.stride != 0) return;
  h.kept.push_back(std::move(observation));
  if (h.kept.size() <= static_cast<size_t>(options_.max_kept_observations)) return;
  // Full: every second one stays, and the stride doubles.
  size_t n = 0;
  for (size_t i = 0; i < h.kept.size(); i += 2) h.kept[n++] = std::move(h.kept[i]);
  h.kept.resize(n);
  h.stride *= 2;
}

std::optional<FoldMap::Ring> FoldMap::Fuse(int label, const History& history,
                                           size_t registered_frames) const {
  if (static_cast<size_t>(history.observations) < MinModelObservations(registered_frames, options_)) {
    return std::nullopt;
  }
  auto [cached, inserted] = fused_.try_emplace(label);
  if (inserted) {
    if (auto ring = FuseModelRing(label, history.kept, options_)) {
      ring->first.first_frame = history.first_frame;
      ring->first.last_frame = history.last_frame;
      ring->first.observations = history.observations;
      ring->first.confidence = RingConfidence(ring->second, history.observations, options_);
      const RingSphere sphere = RingSphere::Of(ring->first.points_world_mm);
      cached->second = Ring{std::move(ring->first), ring->second, sphere};
    }
  }
  return cached->second;
}

void FoldMap::EndFrame(size_t registered_frames) {
  registered_ = registered_frames;
  for (auto it = live_.begin(); it != live_.end();) {
    History& h = it->second;
    const auto revisit = revisits_.find(it->first);
    if (registered_frames - h.last_registered <= static_cast<size_t>(options_.retire_after_frames)) {
      if (!retired_.empty() &&
          h.observations - h.revisit_tested_at >= options_.revisit_check_observations) {
        h.revisit_tested_at = h.observations;
        FindRevisit(it->first, h, registered_frames);
      }
      ++it;
      continue;
    }
    if (revisit != revisits_.end()) {
      // The fold seen again: its ring takes this label's counts.
      Ring& kept = retired_[revisit->second.ring];
      kept = Joined(kept, it->first, h, revisit->second, registered_frames);
      if (h.last_frame >= kept.fold.last_frame) SetEnd(it->first, h, &kept);
      revisits_.erase(revisit);
    } else if (std::optional<Ring> ring = Fuse(it->first, h, registered_frames)) {
      SetEnd(it->first, h, &*ring);
      Retire(*std::move(ring));
    }
    fused_.erase(it->first);
    it = live_.erase(it);
  }
}

void FoldMap::SetEnd(int label, const History& history, Ring* ring) const {
  ring->end_points_world_mm.clear();
  ring->end_sphere = RingSphere{};
  if (auto end = FuseModelRing(label, history.last, options_)) {
    ring->end_points_world_mm = std::move(end->first.points_world_mm);
    ring->end_sphere = RingSphere::Of(ring->end_points_world_mm);
  }
}

void FoldMap::FindRevisit(int label, const History& history, size_t registered_frames) {
  const std::optional<Ring> ring = Fuse(label, history, registered_frames);
  if (!ring) return;
  const double fraction = options_.max_duplicate_distance_fraction;
  std::vector<Eigen::Vector3d> offsets = {Eigen::Vector3d::Zero()};
  if (!revisit_offset_mm_.isZero()) offsets.push_back(revisit_offset_mm_);
  std::optional<size_t> best;
  double best_distance = std::numeric_limits<double>::infinity();
  Eigen::Vector3d best_drift = Eigen::Vector3d::Zero();
  Eigen::Vector3d best_offset = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& offset : offsets) {
    Points3d moved = ring->fold.points_world_mm;
    for (Eigen::Vector3d& p : moved) p += offset;
    RingSphere sphere = ring->sphere;
    sphere.centre += offset;
    for (size_t k = 0; k < retired_.size(); ++k) {
      const Ring& old = retired_[k];
      // A ring observed over the same frames as this label is another fold.
      if (old.fold.last_frame >= history.first_frame) continue;
      if (!Doubles(moved, sphere, old.fold.points_world_mm, old.sphere, fraction) &&
          !Doubles(old.fold.points_world_mm, old.sphere, moved, sphere, fraction)) {
        continue;
      }
      const double distance = RelativeDistance(moved, old.fold.points_world_mm, old.sphere.mean_radius);
      if (distance < best_distance) {
        best_distance = distance;
        best = k;
        best_offset = old.sphere.centre - ring->sphere.centre;
        // Found where it was: the two agree within the doubling distance, and the stronger's
        // geometry stays where it is; found across the drift: it is moved to the old ring's
        // place.
        best_drift = offset.isZero() ? Eigen::Vector3d::Zero() : best_offset;
      }
    }
  }
  if (!best) return;
  revisits_[label] = Revisit{*best, best_drift};
  revisit_offset_mm_ = best_offset;
}

FoldMap::Ring FoldMap::Joined(const Ring& retired, int label, const History& history,
                              const Revisit& revisit, size_t registered_frames) const {
  Ring out = retired;
  if (std::optional<Ring> live = Fuse(label, history, registered_frames);
      live && StrongerRing(live->fold, live->residual, retired.fold, retired.residual)) {
    out.fold.points_world_mm = std::move(live->fold.points_world_mm);
    for (Eigen::Vector3d& p : out.fold.points_world_mm) p += revisit.drift_mm;
    out.fold.closed = live->fold.closed;
    out.fold.circumference_mm = live->fold.circumference_mm;
    out.residual = live->residual;
    out.sphere = RingSphere::Of(out.fold.points_world_mm);
  }
  out.fold.last_frame = std::max(retired.fold.last_frame, history.last_frame);
  out.fold.observations = retired.fold.observations + history.observations;
  out.fold.confidence = RingConfidence(out.residual, out.fold.observations, options_);
  return out;
}

void FoldMap::Retire(Ring ring) {
  for (Ring& kept : retired_) {
    const double fraction = options_.max_duplicate_distance_fraction;
    const bool doubles = Doubles(ring.fold.points_world_mm, ring.sphere, kept.fold.points_world_mm,
                                 kept.sphere, fraction) ||
                         Doubles(kept.fold.points_world_mm, kept.sphere, ring.fold.points_world_mm,
                                 ring.sphere, fraction);
    // A label that began soon after the ring's last label was lost, where that one was lost:
    // the fold found again (the trajectory drifts over a fold's life, and its whole-life ring
    // can lie over the doubling distance from where it was last seen).
    const bool found_again =
        !kept.end_points_world_mm.empty() && kept.fold.last_frame < ring.fold.first_frame &&
        ring.fold.first_frame - kept.fold.last_frame <= options_.retire_after_frames &&
        Doubles(ring.fold.points_world_mm, ring.sphere, kept.end_points_world_mm, kept.end_sphere,
                fraction);
    if (!doubles && !found_again) continue;
    // One fold seen twice: the stronger ring's geometry (as DropDoubledRings orders them), the
    // first label, and the counts of both.
    const int label = std::min(ring.fold.label, kept.fold.label);
    const int64_t first = std::min(ring.fold.first_frame, kept.fold.first_frame);
    const int64_t last = std::max(ring.fold.last_frame, kept.fold.last_frame);
    const int observations = ring.fold.observations + kept.fold.observations;
    // Whichever geometry stays, it keeps the later label's last views.
    if (ring.fold.last_frame >= kept.fold.last_frame) {
      kept.end_points_world_mm = ring.end_points_world_mm;
      kept.end_sphere = ring.end_sphere;
    } else {
      ring.end_points_world_mm = kept.end_points_world_mm;
      ring.end_sphere = kept.end_sphere;
    }
    if (StrongerRing(ring.fold, ring.residual, kept.fold, kept.residual)) kept = std::move(ring);
    kept.fold.label = label;
    kept.fold.first_frame = first;
    kept.fold.last_frame = last;
    kept.fold.observations = observations;
    kept.fold.confidence = RingConfidence(kept.residual, observations, options_);
    return;
  }
  retired_.push_back(std::move(ring));
}

std::vector<RegisteredFold> FoldMap::Rings(size_t registered_frames) const {
  std::vector<RegisteredFold> folds;
  std::vector<double> residuals;
  for (const Ring& ring : retired_) {
    folds.push_back(ring.fold);
    residuals.push_back(ring.residual);
  }
  // A live label seen again reports into its fold's retired ring.
  for (const auto& [label, revisit] : revisits_) {
    const Ring joined = Joined(retired_[revisit.ring], label, live_.at(label), revisit, registered_frames);
    folds[revisit.ring] = joined.fold;
    residuals[revisit.ring] = joined.residual;
  }
  for (const auto& [label, history] : live_) {
    if (revisits_.count(label) > 0) continue;
    if (std::optional<Ring> ring = Fuse(label, history, registered_frames)) {
      folds.push_back(std::move(ring->fold));
      residuals.push_back(ring->residual);
    }
  }
  return DropDoubledRings(std::move(folds), residuals, options_.max_duplicate_distance_fraction,
                          retired_.size());
}

size_t FoldMap::kept_observations() const {
  size_t n = 0;
  for (const auto& [label, history] : live_) n += history.kept.size();
  return n;
}

}  // namespace haustra
