#include "core/pipeline/motion.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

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
                                              const MotionOptions& options, std::mt19937& rng,
                                              const Points3d* target_rays) {
  if (auto s = options.Validate(); !s.ok()) return s;
  if (q.size() != p.size()) return absl::InvalidArgumentError("q_ref and p_target differ in size");
  if (target_rays && target_rays->size() != q.size())
    return absl::InvalidArgumentError("target_rays and q_ref differ in size");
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
  if (options.refine_on_rays && target_rays) {
    // Ray errors of the inliers under the 3D-3D estimate.
    const Eigen::Isometry3d target_from_ref = best.inverse();
    std::vector<double> errors;
    for (int i : best_idx) {
      const Eigen::Vector3d x = (target_from_ref * q[i]).normalized();
      errors.push_back(std::acos(std::clamp(x.dot((*target_rays)[i]), -1.0, 1.0)));
    }
    std::vector<double> sorted = errors;
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    const double limit = options.ray_outlier_factor * std::max(sorted[sorted.size() / 2], 1e-4);
    std::vector<cv::Point3d> object;
    std::vector<cv::Point2d> image;
    for (size_t k = 0; k < best_idx.size(); ++k) {
      const Eigen::Vector3d& ray = (*target_rays)[best_idx[k]];
      if (errors[k] > limit || ray.z() < 0.05) continue;
      const Eigen::Vector3d& x = q[best_idx[k]];
      object.emplace_back(x.x(), x.y(), x.z());
      image.emplace_back(ray.x() / ray.z(), ray.y() / ray.z());
    }
    if (static_cast<int>(object.size()) >= options.min_correspondences) {
      cv::Mat rvec, tvec;
      cv::Mat rmat;
      cv::eigen2cv(Eigen::Matrix3d(target_from_ref.linear()), rmat);
      cv::Rodrigues(rmat, rvec);
      tvec = (cv::Mat_<double>(3, 1) << target_from_ref.translation().x(),
              target_from_ref.translation().y(), target_from_ref.translation().z());
      cv::solvePnPRefineLM(object, image, cv::Matx33d::eye(), cv::noArray(), rvec, tvec);
      cv::Rodrigues(rvec, rmat);
      Eigen::Matrix3d r;
      cv::cv2eigen(rmat, r);
      Eigen::Isometry3d refined = Eigen::Isometry3d::Identity();
      refined.linear() = r;
      refined.translation() = Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
      if (refined.matrix().allFinite()) best = refined.inverse();
    }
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
                         const std::vector<bool>& target_valid, const cv::Mat& flow,
                         const CorrespondenceOptions& options, Points3d* q_ref, Points3d* p_target,
                         const Camera* camera, Points3d* target_rays, std::vector<int>* ref_indices) {
  if (target_px.size() < 2) return;
  const int n = static_cast<int>(ref_px.size());
  for (int i = 0; i < n; ++i) {
    if (!ref_valid[i]) continue;
    Eigen::Vector2d sample = ref_px[i];
    if (options.flow_offset_px > 0.0 && n >= 3) {
      const Eigen::Vector2d tangent = ref_px[std::min(n - 1, i + 1)] - ref_px[std::max(0, i - 1)];
      Eigen::Vector2d normal(-tangent.y(), tangent.x());
      if (normal.norm() > 1e-9) {
        normal.normalize();
        if (normal.dot(ref_px[i] - options.lumen_px) < 0.0) normal = -normal;
        sample += options.flow_offset_px * normal;
      }
    }
    const Eigen::Vector2d warped = ref_px[i] + FlowAt(flow, sample);
    int j = -1;
    const double d = DistanceToPolyline(warped, target_px, &j);
    if (j < 0 || d > options.max_distance_px || !target_valid[j]) continue;
    if (camera && target_rays) {
      const auto ray = camera->Unproject(warped);
      if (!ray) continue;
      target_rays->push_back(*ray);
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

namespace haustra {

absl::Status EpipolarOptions::Validate() const {
  if (!(ransac_threshold > 0.0)) return absl::InvalidArgumentError("ransac_threshold must be > 0");
  if (!(confidence > 0.0 && confidence < 1.0)) return absl::InvalidArgumentError("confidence must be in (0, 1)");
  if (!(min_median_parallax_rad >= 0.0)) return absl::InvalidArgumentError("min_median_parallax_rad < 0");
  if (!(min_ray_z > 0.0 && min_ray_z < 1.0)) return absl::InvalidArgumentError("min_ray_z must be in (0, 1)");
  if (min_points < 5) return absl::InvalidArgumentError("min_points must be >= 5");
  if (ransac_max_iterations < 1) return absl::InvalidArgumentError("ransac_max_iterations must be >= 1");
  if (refine_iterations < 0) return absl::InvalidArgumentError("refine_iterations must be >= 0");
  if (!(refine_inlier_rad > 0.0)) return absl::InvalidArgumentError("refine_inlier_rad must be > 0");
  if (!(start_inlier_factor >= 1.0)) return absl::InvalidArgumentError("start_inlier_factor must be >= 1");
  if (cauchy_rounds < 0) return absl::InvalidArgumentError("cauchy_rounds must be >= 0");
  if (!(cauchy_cutoff >= 1.0)) return absl::InvalidArgumentError("cauchy_cutoff must be >= 1");
  return absl::OkStatus();
}

double EpipolarAngleError(const Eigen::Vector3d& a, const Eigen::Vector3d& b_target,
                          const Eigen::Isometry3d& ref_from_target) {
  const Eigen::Vector3d n = ref_from_target.translation().cross(ref_from_target.linear() * b_target);
  const double len = n.norm();
  if (len < 1e-12) return 0.0;
  return std::asin(std::clamp(a.dot(n) / (len * a.norm()), -1.0, 1.0));
}

std::vector<bool> EpipolarInliers(const Points3d& ref_rays, const Points3d& target_rays,
                                  const Eigen::Isometry3d& ref_from_target, const EpipolarOptions& options) {
  std::vector<bool> inlier(ref_rays.size(), false);
  for (size_t i = 0; i < ref_rays.size(); ++i) {
    if (ref_rays[i].z() < options.min_ray_z || target_rays[i].z() < options.min_ray_z) continue;
    inlier[i] = std::abs(EpipolarAngleError(ref_rays[i], target_rays[i], ref_from_target)) <= options.refine_inlier_rad;
  }
  return inlier;
}

namespace {

// The rotation and translation direction of ref_from_target as 5 parameters about a start
// pose: a rotation vector applied on the left, and a step in the tangent plane of the unit
// translation.
class EpipolarRefinement : public cv::LMSolver::Callback {
 public:
  // w: per-ray weights of the squared errors (empty = 1).
  EpipolarRefinement(const Points3d& a, const Points3d& b, const Eigen::Isometry3d& start,
                     std::vector<double> w = {})
      : a_(a), b_(b), r0_(start.linear()), t0_(start.translation().normalized()) {
    for (double v : w) sqrt_w_.push_back(std::sqrt(v));
    const Eigen::Vector3d helper = std::abs(t0_.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
    e1_ = t0_.cross(helper).normalized();
    e2_ = t0_.cross(e1_);
  }
  Eigen::Isometry3d Pose(const double* x) const {
    Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
    const Eigen::Vector3d w(x[0], x[1], x[2]);
    const double angle = w.norm();
    out.linear() = (angle > 0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity()) * r0_;
    out.translation() = (t0_ + x[3] * e1_ + x[4] * e2_).normalized();
    return out;
  }
  void Errors(const double* x, double* err) const {
    const Eigen::Isometry3d pose = Pose(x);
    for (size_t i = 0; i < a_.size(); ++i) err[i] = EpipolarAngleError(a_[i], b_[i], pose);
    if (!sqrt_w_.empty())
      for (size_t i = 0; i < a_.size(); ++i) err[i] *= sqrt_w_[i];
  }
  bool compute(cv::InputArray param, cv::OutputArray err, cv::OutputArray jac) const override {
    cv::Mat x = param.getMat();
    const int n = static_cast<int>(a_.size());
    err.create(n, 1, CV_64F);
    cv::Mat e = err.getMat();
    double p[5];
    for (int k = 0; k < 5; ++k) p[k] = x.at<double>(k);
    Errors(p, e.ptr<double>());
    if (jac.needed()) {
      // Analytic Jacobian. e = asin(a . n / |n|), n = t x c, c = R b. A rotation step d on the
      // left (R <- exp(d) R; x[0..2] compose that way, exactly so at small |x|) moves c by
      // d x c, so n by t x (d x c); the tangent steps of t move it by (e_k - t (t . e_k)) / |u|
      // (u the unnormalised direction), so dn/dx_k = that x c.
      jac.create(n, 5, CV_64F);
      cv::Mat j = jac.getMat();
      const Eigen::Isometry3d pose = Pose(p);
      const Eigen::Vector3d t = pose.translation();
      const Eigen::Vector3d u = t0_ + p[3] * e1_ + p[4] * e2_;
      const double inv_u = 1.0 / u.norm();
      const Eigen::Vector3d dt1 = (e1_ - t * t.dot(e1_)) * inv_u, dt2 = (e2_ - t * t.dot(e2_)) * inv_u;
      for (int i = 0; i < n; ++i) {
        double* row = j.ptr<double>(i);
        const Eigen::Vector3d c = pose.linear() * b_[i];
        const Eigen::Vector3d nv = t.cross(c);
        const double len = nv.norm();
        const Eigen::Vector3d a = a_[i].normalized();
        if (len < 1e-12) {
          std::fill(row, row + 5, 0.0);
          continue;
        }
        const double f = std::clamp(a.dot(nv) / len, -1.0, 1.0);
        const double de_df = 1.0 / std::sqrt(std::max(1e-12, 1.0 - f * f));
        const Eigen::Vector3d g = de_df * (a - f * nv / len) / len;  // de/dn
        // de/dd: g . (t x (d x c)) = (d x c) . (g x t) = d . (c x (g x t)).
        const Eigen::Vector3d drot = c.cross(g.cross(t));
        row[0] = drot.x();
        row[1] = drot.y();
        row[2] = drot.z();
        row[3] = g.dot(dt1.cross(c));
        row[4] = g.dot(dt2.cross(c));
        if (!sqrt_w_.empty())
          for (int k = 0; k < 5; ++k) row[k] *= sqrt_w_[i];
      }
    }
    return true;
  }

 private:
  const Points3d& a_;
  const Points3d& b_;
  std::vector<double> sqrt_w_;
  Eigen::Matrix3d r0_;
  Eigen::Vector3d t0_, e1_, e2_;
};

// Refines ref_from_target (unit translation) on the rays whose angular epipolar error is below
// inlier_rad, twice (the refined model re-selects its inliers).
Eigen::Isometry3d RefineEpipolar(const Points3d& ref_rays, const Points3d& target_rays,
                                 const Eigen::Isometry3d& start, const EpipolarOptions& options) {
  Eigen::Isometry3d pose = start;
  const bool cauchy = options.cauchy_rounds > 0;
  const int rounds = cauchy ? options.cauchy_rounds : 2;
  const double sigma = options.refine_inlier_rad;
  for (int round = 0; round < rounds; ++round) {
    Points3d a, b;
    std::vector<double> w;
    for (size_t i = 0; i < ref_rays.size(); ++i) {
      if (ref_rays[i].z() < options.min_ray_z || target_rays[i].z() < options.min_ray_z) continue;
      const double e = std::abs(EpipolarAngleError(ref_rays[i], target_rays[i], pose));
      if (e > (cauchy ? options.cauchy_cutoff * sigma : sigma)) continue;
      a.push_back(ref_rays[i]);
      b.push_back(target_rays[i]);
      if (cauchy) w.push_back(1.0 / (1.0 + (e / sigma) * (e / sigma)));
    }
    if (static_cast<int>(a.size()) < options.min_points) break;
    auto callback = cv::makePtr<EpipolarRefinement>(a, b, pose, std::move(w));
    cv::Mat x = cv::Mat::zeros(5, 1, CV_64F);
    cv::LMSolver::create(callback, options.refine_iterations)->run(x);
    const Eigen::Isometry3d refined = callback->Pose(x.ptr<double>());
    if (!refined.matrix().allFinite()) break;
    pose = refined;
  }
  return pose;
}

// The inlier statistics of an epipolar pose: rms error, median parallax (the translation
// direction is undefined below options.min_median_parallax_rad).
absl::StatusOr<EpipolarMotion> FinishEpipolar(const Points3d& ref_rays, const Points3d& target_rays,
                                              const Eigen::Isometry3d& pose, std::vector<bool> inlier,
                                              const EpipolarOptions& options) {
  EpipolarMotion out;
  out.ref_from_target_unit = pose;
  out.inlier_mask = std::move(inlier);
  // Cheirality: the angular epipolar error is the same for t and -t (a refinement started
  // forwards stays forwards when the capsule backs away), so the sign is the one that puts more
  // of the inliers in front of both cameras.
  Eigen::Isometry3d flipped = pose;
  flipped.translation() = -pose.translation();
  int in_front = 0, in_front_flipped = 0;
  for (size_t i = 0; i < ref_rays.size(); ++i) {
    if (!out.inlier_mask[i]) continue;
    if (TriangulateAlongReferenceRay(ref_rays[i], target_rays[i], pose) > 0.0) ++in_front;
    if (TriangulateAlongReferenceRay(ref_rays[i], target_rays[i], flipped) > 0.0) ++in_front_flipped;
  }
  if (in_front_flipped > in_front) out.ref_from_target_unit = flipped;
  std::vector<double> parallax;
  double sum2 = 0.0;
  for (size_t i = 0; i < ref_rays.size(); ++i) {
    if (!out.inlier_mask[i]) continue;
    ++out.inliers;
    const double e = EpipolarAngleError(ref_rays[i], target_rays[i], pose);
    sum2 += e * e;
    const Eigen::Vector3d b = pose.linear() * target_rays[i];
    parallax.push_back(std::acos(std::clamp(ref_rays[i].dot(b), -1.0, 1.0)));
  }
  if (out.inliers > 0) out.rms_error_rad = std::sqrt(sum2 / out.inliers);
  if (parallax.empty()) return absl::FailedPreconditionError("no epipolar inlier");
  std::nth_element(parallax.begin(), parallax.begin() + parallax.size() / 2, parallax.end());
  out.median_parallax_rad = parallax[parallax.size() / 2];
  if (out.median_parallax_rad < options.min_median_parallax_rad)
    return absl::OutOfRangeError("parallax too small for the translation direction");
  return out;
}

}  // namespace

Eigen::Isometry3d RefineEpipolarMotion(const Points3d& ref_rays, const Points3d& target_rays,
                                       const Eigen::Isometry3d& start, const EpipolarOptions& options) {
  Eigen::Isometry3d unit = start;
  if (unit.translation().norm() < 1e-12) unit.translation() = Eigen::Vector3d::UnitZ();
  unit.translation().normalize();
  return RefineEpipolar(ref_rays, target_rays, unit, options);
}

double TriangulateAlongReferenceRay(const Eigen::Vector3d& a, const Eigen::Vector3d& b_target,
                                    const Eigen::Isometry3d& ref_from_target, double* parallax_rad) {
  const Eigen::Vector3d b = ref_from_target.linear() * b_target;
  const Eigen::Vector3d c = ref_from_target.translation();
  const double ab = std::clamp(a.dot(b), -1.0, 1.0);
  if (parallax_rad) *parallax_rad = std::acos(ab);
  const double denom = 1.0 - ab * ab;
  if (denom < 1e-12) return 0.0;
  // min |l a - (c + m b)|^2: l = (a.c - (a.b)(b.c)) / (1 - (a.b)^2), m = ((a.b)(a.c) - b.c) / (1 - (a.b)^2)
  const double l = (a.dot(c) - ab * b.dot(c)) / denom;
  const double m = (ab * a.dot(c) - b.dot(c)) / denom;
  if (m <= 0.0) return 0.0;
  return l;
}

absl::StatusOr<EpipolarMotion> EstimateEpipolarMotion(const Points3d& ref_rays,
                                                      const Points3d& target_rays,
                                                      const EpipolarOptions& options) {
  if (auto s = options.Validate(); !s.ok()) return s;
  if (ref_rays.size() != target_rays.size()) return absl::InvalidArgumentError("ray lists differ in size");
  std::vector<cv::Point2d> p1, p2;
  std::vector<int> index;
  for (size_t i = 0; i < ref_rays.size(); ++i) {
    const auto& a = ref_rays[i];
    const auto& b = target_rays[i];
    if (a.z() < options.min_ray_z || b.z() < options.min_ray_z) continue;
    p1.emplace_back(a.x() / a.z(), a.y() / a.z());
    p2.emplace_back(b.x() / b.z(), b.y() / b.z());
    index.push_back(static_cast<int>(i));
  }
  if (static_cast<int>(p1.size()) < options.min_points)
    return absl::FailedPreconditionError("too few rays for the epipolar motion");
  cv::Mat mask;
  // OpenCV's RANSAC here seeds its own local generator (not cv::theRNG): deterministic.
  const cv::Mat e = cv::findEssentialMat(p1, p2, cv::Mat::eye(3, 3, CV_64F), cv::RANSAC,
                                         options.confidence, options.ransac_threshold,
                                         options.ransac_max_iterations, mask);
  if (e.rows != 3 || e.cols != 3) return absl::FailedPreconditionError("no essential matrix");
  cv::Mat r, t;
  const int good = cv::recoverPose(e, p1, p2, cv::Mat::eye(3, 3, CV_64F), r, t, mask);
  if (good < options.min_points) return absl::FailedPreconditionError("too few points in front");
  Eigen::Matrix3d rot;
  cv::cv2eigen(r, rot);
  Eigen::Vector3d trans(t.at<double>(0), t.at<double>(1), t.at<double>(2));
  Eigen::Isometry3d target_from_ref = Eigen::Isometry3d::Identity();
  target_from_ref.linear() = rot;
  target_from_ref.translation() = trans.normalized();
  Eigen::Isometry3d pose = target_from_ref.inverse();
  std::vector<bool> inlier(ref_rays.size(), false);
  if (options.refine_iterations > 0) {
    pose = RefineEpipolar(ref_rays, target_rays, pose, options);
    inlier = EpipolarInliers(ref_rays, target_rays, pose, options);
  } else {
    for (size_t k = 0; k < index.size(); ++k) inlier[index[k]] = mask.at<uint8_t>(static_cast<int>(k)) != 0;
  }
  return FinishEpipolar(ref_rays, target_rays, pose, std::move(inlier), options);
}

absl::StatusOr<EpipolarMotion> RefineEpipolarFromStarts(const Points3d& ref_rays, const Points3d& target_rays,
                                                        const std::vector<Eigen::Isometry3d>& starts,
                                                        const EpipolarOptions& options) {
  if (auto s = options.Validate(); !s.ok()) return s;
  if (ref_rays.size() != target_rays.size()) return absl::InvalidArgumentError("ray lists differ in size");
  if (starts.empty()) return absl::InvalidArgumentError("no start pose");
  const double thr2 = options.refine_inlier_rad * options.refine_inlier_rad;
  EpipolarOptions wide = options;
  wide.refine_inlier_rad = options.start_inlier_factor * options.refine_inlier_rad;
  wide.cauchy_rounds = 0;  // the wide stage only gathers the inliers: a hard threshold
  double best_cost = std::numeric_limits<double>::infinity();
  Eigen::Isometry3d best = Eigen::Isometry3d::Identity();
  for (const auto& start : starts) {
    if (!start.matrix().allFinite() || start.translation().norm() < 1e-12) continue;
    // A start can be some tenths of a degree off (a 3D-3D Omega): its inliers are first taken
    // within the wider threshold, then the refined pose re-selects them at refine_inlier_rad.
    Eigen::Isometry3d pose = start;
    if (options.start_inlier_factor > 1.0) pose = RefineEpipolarMotion(ref_rays, target_rays, pose, wide);
    pose = RefineEpipolarMotion(ref_rays, target_rays, pose, options);
    double cost = 0.0;
    for (size_t i = 0; i < ref_rays.size(); ++i) {
      if (ref_rays[i].z() < options.min_ray_z || target_rays[i].z() < options.min_ray_z) continue;
      const double e = EpipolarAngleError(ref_rays[i], target_rays[i], pose);
      cost += std::min(e * e, thr2);
    }
    if (cost < best_cost) {
      best_cost = cost;
      best = pose;
    }
  }
  if (!std::isfinite(best_cost)) return absl::InvalidArgumentError("no valid start pose");
  std::vector<bool> inlier = EpipolarInliers(ref_rays, target_rays, best, options);
  if (std::count(inlier.begin(), inlier.end(), true) < options.min_points) return absl::FailedPreconditionError("too few epipolar inliers from the start poses");
  return FinishEpipolar(ref_rays, target_rays, best, std::move(inlier), options);
}

}  // namespace haustra
