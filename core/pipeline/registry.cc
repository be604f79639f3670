#include "core/pipeline/registry.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <tuple>

namespace haustra {
namespace {

constexpr int kMaxProbePoints = 64;  // warped points probed per contour pair

}  // namespace

absl::Status RegistryOptions::Validate() const {
  if (!(max_mean_distance_fraction > 0.0)) return absl::InvalidArgumentError("max_mean_distance_fraction must be > 0");
  if (!(overlap_distance_factor >= 1.0)) return absl::InvalidArgumentError("overlap_distance_factor must be >= 1");
  if (!(min_overlap_fraction > 0.0 && min_overlap_fraction <= 1.0))
    return absl::InvalidArgumentError("min_overlap_fraction must be in (0, 1]");
  if (!(previous_frame_distance_factor >= 1.0)) return absl::InvalidArgumentError("previous_frame_distance_factor must be >= 1");
  if (retire_after_frames < 1) return absl::InvalidArgumentError("retire_after_frames must be >= 1");
  return absl::OkStatus();
}


double LongestSegment(const std::vector<Eigen::Vector2d>& line) {
  double longest_squared = 0.0;
  for (size_t i = 0; i + 1 < line.size(); ++i)
    longest_squared = std::max(longest_squared, (line[i + 1] - line[i]).squaredNorm());
  return std::sqrt(longest_squared);
}

// The registry and the correspondences ask this for every point of one contour against a whole
// other contour, so it is kept sublinear where it can be while returning exactly what testing
// every segment in order gives (the first segment at the smallest distance wins):
// - Squared distances are compared; the square root is taken only for a candidate nearer than
//   the best so far (sqrt is monotonic and correctly rounded, and a candidate replaces the best
//   only when its rounded distance is strictly smaller).
// - Every point of segments i .. i+k-1 lies within k * longest of vertex i along the line, so
//   when vertex i is at least that much (plus a margin far above rounding) farther than the
//   bound (the best so far, or max_distance_px), none of those segments can be strictly nearer
//   than the bound: they are skipped.
double DistanceToPolylineWithin(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line,
                                double longest, double max_distance_px, int* nearest_vertex) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  double best = kInf;
  int best_vertex = -1;
  if (line.size() == 1) {
    best = (p - line[0]).norm();
    best_vertex = 0;
  }
  // A distance equal to max_distance_px must still be found exactly: the bound sits just above.
  double bound = max_distance_px < kInf ? max_distance_px * (1.0 + 1e-12) + 1e-9 : kInf;
  // Without a bound: a vertex lies on the line, so the nearest of every 4th vertex bounds the
  // distance from the start (the bound only prunes: best still comes from the scan in order).
  // A caller's bound (a few px) already prunes more cheaply than that quarter scan.
  constexpr size_t kSeedStride = 4;
  if (bound == kInf && line.size() >= 4 * kSeedStride) {
    double nearest_squared = kInf;
    for (size_t i = 0; i < line.size(); i += kSeedStride)
      nearest_squared = std::min(nearest_squared, (p - line[i]).squaredNorm());
    bound = std::min(bound, std::sqrt(nearest_squared) * (1.0 + 1e-12) + 1e-9);
  }
  double best_squared = kInf;
  for (size_t i = 0; i + 1 < line.size();) {
    const Eigen::Vector2d ap = p - line[i];
    const double vertex_squared = ap.squaredNorm();
    if (longest > 0.0 && bound < kInf) {
      const double margin = 1e-9 * (1.0 + bound);
      const double reach = bound + longest + margin;
      if (vertex_squared > reach * reach) {
        const double skip = std::floor((std::sqrt(vertex_squared) - bound - margin) / longest);
        if (skip >= 1.0) {
          i += static_cast<size_t>(std::min(skip, static_cast<double>(line.size())));
          continue;
        }
      }
    }
    const Eigen::Vector2d ab = line[i + 1] - line[i];
    const double len2 = ab.squaredNorm();
    const double t = len2 > 0 ? std::clamp(ap.dot(ab) / len2, 0.0, 1.0) : 0.0;
    const double d2 = (line[i] + t * ab - p).squaredNorm();
    if (d2 < best_squared) {
      const double d = std::sqrt(d2);
      if (d < best) {
        best = d;
        best_squared = d2;
        best_vertex = static_cast<int>(t < 0.5 ? i : i + 1);
        bound = std::min(bound, best);
      }
    }
    ++i;
  }
  if (nearest_vertex) *nearest_vertex = best_vertex;
  return best;
}

double DistanceToPolyline(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line,
                          int* nearest_vertex) {
  return DistanceToPolylineWithin(p, line, LongestSegment(line),
                                  std::numeric_limits<double>::infinity(), nearest_vertex);
}

bool ContourMatchCost(const std::vector<Eigen::Vector2d>& warped_reference,
                      const std::vector<Eigen::Vector2d>& target, double overlap_distance_px,
                      double* mean_distance_px, double* overlap_fraction) {
  if (warped_reference.empty() || target.size() < 2) return false;
  // Bounding-box rejection.
  Eigen::Vector2d lo = target[0], hi = target[0];
  for (const auto& q : target) { lo = lo.cwiseMin(q); hi = hi.cwiseMax(q); }
  lo.array() -= overlap_distance_px;
  hi.array() += overlap_distance_px;
  const double longest = LongestSegment(target);
  const int n = static_cast<int>(warped_reference.size());
  const int step = std::max(1, n / kMaxProbePoints);
  int probes = 0, overlapping = 0;
  double sum = 0.0;
  for (int i = 0; i < n; i += step) {
    ++probes;
    const auto& p = warped_reference[i];
    if ((p.array() < lo.array()).any() || (p.array() > hi.array()).any()) continue;
    // Only distances up to overlap_distance_px count, and those come out exact.
    const double d = DistanceToPolylineWithin(p, target, longest, overlap_distance_px, nullptr);
    if (d <= overlap_distance_px) { ++overlapping; sum += d; }
  }
  if (overlapping == 0) return false;
  // Coverage relative to the shorter contour (a partial target covers only part of a ring).
  const double ref_len_points = n, tgt_len_points = static_cast<double>(target.size());
  const double covered_points = static_cast<double>(overlapping) / probes * ref_len_points;
  *overlap_fraction = std::min(1.0, covered_points / std::min(ref_len_points, tgt_len_points));
  *mean_distance_px = sum / overlapping;
  return true;
}

std::vector<int> MatchContours(const std::vector<std::vector<Eigen::Vector2d>>& reference,
                               const std::vector<std::vector<Eigen::Vector2d>>& target,
                               const FlowField& flow, double max_mean_distance_px,
                               const RegistryOptions& options) {
  std::vector<int> match(target.size(), -1);
  std::vector<std::tuple<double, int, int>> candidates;  // cost, ref, target
  const double overlap_px = max_mean_distance_px * options.overlap_distance_factor;
  for (size_t r = 0; r < reference.size(); ++r) {
    std::vector<Eigen::Vector2d> warped;
    warped.reserve(reference[r].size());
    for (const auto& p : reference[r]) warped.push_back(p + flow.At(p));
    for (size_t t = 0; t < target.size(); ++t) {
      double cost, overlap;
      if (!ContourMatchCost(warped, target[t], overlap_px, &cost, &overlap)) continue;
      if (overlap < options.min_overlap_fraction || cost > max_mean_distance_px) continue;
      // Prefer good overlap: cost grows as coverage falls.
      candidates.emplace_back(cost / overlap, static_cast<int>(r), static_cast<int>(t));
    }
  }
  std::sort(candidates.begin(), candidates.end());
  std::vector<bool> ref_used(reference.size(), false);
  for (const auto& [cost, r, t] : candidates) {
    if (ref_used[r] || match[t] >= 0) continue;
    ref_used[r] = true;
    match[t] = r;
  }
  return match;
}

int LabelRegistry::NewLabel(int64_t frame_index) {
  const int label = next_label_++;
  last_seen_[label] = frame_index;
  return label;
}

std::vector<int> LabelRegistry::SetReference(int64_t frame_index, std::vector<LabelledContour2d> contours) {
  std::vector<int> labels;
  for (auto& c : contours) {
    if (c.label < 0) c.label = NewLabel(frame_index);
    last_seen_[c.label] = frame_index;
    labels.push_back(c.label);
  }
  reference_ = std::move(contours);
  previous_ = reference_;
  reference_index_ = frame_index;
  return labels;
}

std::vector<int> LabelRegistry::Assign(int64_t frame_index,
                                       const std::vector<std::vector<Eigen::Vector2d>>& target,
                                       const FlowField& flow, int image_min_side_px) {
  const double threshold_px = options_.max_mean_distance_fraction * image_min_side_px;
  std::vector<int> labels(target.size(), -1);
  std::vector<bool> used_label;
  std::vector<std::vector<Eigen::Vector2d>> ref_points;
  for (const auto& c : reference_) ref_points.push_back(c.points_px);
  if (!flow.empty()) {
    const auto match = MatchContours(ref_points, target, flow, threshold_px, options_);
    for (size_t t = 0; t < target.size(); ++t)
      if (match[t] >= 0) labels[t] = reference_[match[t]].label;
  }
  // Unmatched: try the previous frame's contours (no flow: small frame-to-frame motion).
  std::vector<int> remaining_targets;
  std::vector<std::vector<Eigen::Vector2d>> remaining_target_points;
  for (size_t t = 0; t < target.size(); ++t) {
    if (labels[t] < 0) { remaining_targets.push_back(static_cast<int>(t)); remaining_target_points.push_back(target[t]); }
  }
  if (!remaining_targets.empty()) {
    std::vector<std::vector<Eigen::Vector2d>> prev_points;
    std::vector<int> prev_labels;
    for (const auto& c : previous_) {
      if (std::find(labels.begin(), labels.end(), c.label) != labels.end()) continue;
      prev_points.push_back(c.points_px);
      prev_labels.push_back(c.label);
    }
    const auto match = MatchContours(prev_points, remaining_target_points, cv::Mat(),
                                     threshold_px * options_.previous_frame_distance_factor, options_);
    for (size_t k = 0; k < remaining_targets.size(); ++k) {
      if (match[k] >= 0) labels[remaining_targets[k]] = prev_labels[match[k]];
    }
  }
  for (auto& l : labels) {
    if (l < 0) l = NewLabel(frame_index);
    last_seen_[l] = frame_index;
  }
  previous_.clear();
  for (size_t t = 0; t < target.size(); ++t) previous_.push_back({labels[t], target[t]});
  return labels;
}

std::vector<int> LabelRegistry::ActiveLabels(int64_t frame_index) const {
  std::vector<int> out;
  for (const auto& [label, seen] : last_seen_)
    if (frame_index - seen <= options_.retire_after_frames) out.push_back(label);
  return out;
}

}  // namespace haustra
