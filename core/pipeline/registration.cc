#include "core/pipeline/registration.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Geometry>

#include "core/pipeline/registry.h"

namespace haustra {
namespace {

Eigen::Isometry3d Fit(const Points3d& q, const Points3d& p, const std::vector<int>& idx) {
  Eigen::Matrix3Xd src(3, idx.size()), dst(3, idx.size());
  for (size_t k = 0; k < idx.size(); ++k) {
    src.col(k) = p[idx[k]];
    dst.col(k) = q[idx[k]];
  }
  // Rigid (no scaling): dst ~ T * src, i.e. ref_from_target.
  const Eigen::Matrix4d t = Eigen::umeyama(src, dst, false);
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = t.topLeftCorner<3, 3>();
  out.translation() = t.topRightCorner<3, 1>();
  return out;
}

}  // namespace

absl::Status MotionOptions::Validate() const {
  if (ransac_iterations < 1) return absl::InvalidArgumentError("ransac_iterations must be >= 1");
  if (!(inlier_fraction_of_depth > 0.0)) return absl::InvalidArgumentError("inlier_fraction_of_depth must be > 0");
  if (refit_rounds < 0) return absl::InvalidArgumentError("refit_rounds must be >= 0");
  if (min_correspondences < 3) return absl::InvalidArgumentError("min_correspondences must be >= 3");
  return absl::OkStatus();
}

absl::StatusOr<MotionEstimate> EstimateMotion(const Points3d& q, const Points3d& p,
                                              const MotionOptions& options, std::mt19937& rng) {
  if (auto s = options.Validate(); !s.ok()) return s;
  if (q.size() != p.size()) return absl::InvalidArgumentError("q_ref and p_target differ in size");
  const int n = static_cast<int>(q.size());
  if (n < options.min_correspondences) {
    return absl::FailedPreconditionError("too few correspondences for the motion");
  }
  std::vector<double> depths(n);
  for (int i = 0; i < n; ++i) depths[i] = q[i].norm();
  std::nth_element(depths.begin(), depths.begin() + n / 2, depths.end());
  const double threshold = options.inlier_fraction_of_depth * depths[n / 2];
  const double threshold2 = threshold * threshold;

  auto inliers_of = [&](const Eigen::Isometry3d& t, std::vector<int>* idx, double* cost) {
    idx->clear();
    *cost = 0.0;
    for (int i = 0; i < n; ++i) {
      const double r2 = (q[i] - t * p[i]).squaredNorm();
      if (r2 < threshold2) { idx->push_back(i); *cost += r2; } else { *cost += threshold2; }
    }
  };

  std::uniform_int_distribution<int> pick(0, n - 1);
  Eigen::Isometry3d best = Fit(q, p, [&] { std::vector<int> all(n); for (int i = 0; i < n; ++i) all[i] = i; return all; }());
  std::vector<int> best_idx, idx;
  double best_cost;
  inliers_of(best, &best_idx, &best_cost);
  for (int it = 0; it < options.ransac_iterations; ++it) {
    std::vector<int> sample{pick(rng), pick(rng), pick(rng)};
    if (sample[0] == sample[1] || sample[1] == sample[2] || sample[0] == sample[2]) continue;
    // Degenerate (collinear) minimal sets give no rotation.
    const Eigen::Vector3d a = p[sample[1]] - p[sample[0]], b = p[sample[2]] - p[sample[0]];
    if (a.cross(b).norm() < 1e-6 * a.norm() * b.norm() + 1e-12) continue;
    const Eigen::Isometry3d t = Fit(q, p, sample);
    double cost;
    inliers_of(t, &idx, &cost);  // MSAC cost
    if (cost < best_cost) { best_cost = cost; best = t; best_idx = idx; }
  }
  for (int round = 0; round < options.refit_rounds && static_cast<int>(best_idx.size()) >= 3; ++round) {
    best = Fit(q, p, best_idx);
    double cost;
    inliers_of(best, &best_idx, &cost);
  }
  if (static_cast<int>(best_idx.size()) < options.min_correspondences) {
    return absl::FailedPreconditionError("too few inliers for the motion");
  }
  MotionEstimate out;
  out.ref_from_target = best;
  out.correspondences = n;
  out.inliers = static_cast<int>(best_idx.size());
  out.inlier_mask.assign(n, false);
  double sum = 0.0;
  for (int i : best_idx) {
    out.inlier_mask[i] = true;
    sum += (q[i] - best * p[i]).squaredNorm();
  }
  out.rms_residual = std::sqrt(sum / best_idx.size());
  return out;
}

void FoldCorrespondences(const std::vector<Eigen::Vector2d>& ref_px, const Points3d& ref_3d,
                         const std::vector<bool>& ref_valid,
                         const std::vector<Eigen::Vector2d>& target_px, const Points3d& target_3d,
                         const std::vector<bool>& target_valid, const FlowField& flow,
                         const CorrespondenceOptions& options, Points3d* q_ref, Points3d* p_target,
                         const Camera* camera, Points3d* target_rays, std::vector<int>* ref_indices) {
  if (target_px.size() < 2) return;
  const int n = static_cast<int>(ref_px.size());
  const double longest_px = LongestSegment(target_px);
  for (int i = 0; i < n; ++i) {
    if (!ref_valid[i]) continue;
    const Eigen::Vector2d warped = ref_px[i] + flow.At(ref_px[i]);
    int j = -1;
    const double d = DistanceToPolylineWithin(warped, target_px, longest_px, options.max_distance_px, &j);
    if (j < 0 || d > options.max_distance_px || !target_valid[j]) continue;
    if (camera) {
      const auto ray = camera->Unproject(warped);
      if (!ray) continue;
      if (target_rays) target_rays->push_back(*ray);
    }
    if (ref_indices) ref_indices->push_back(i);
    q_ref->push_back(ref_3d[i]);
    p_target->push_back(target_3d[j]);
  }
}

bool BestOmega::Offer(int64_t index, const MotionEstimate& estimate) {
  if (frame_index >= 0 && estimate.rms_residual >= rms_residual) return false;
  frame_index = index;
  ref_from_target = estimate.ref_from_target;
  rms_residual = estimate.rms_residual;
  return true;
}

}  // namespace haustra
