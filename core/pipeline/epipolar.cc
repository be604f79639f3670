#include "core/pipeline/epipolar.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include <Eigen/Cholesky>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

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
  EpipolarRefinement(const Points3d& a, const Points3d& b, const Eigen::Isometry3d& start)
      : a_(a), b_(b), r0_(start.linear()), t0_(start.translation().normalized()) {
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
      }
    }
    return true;
  }

 private:
  const Points3d& a_;
  const Points3d& b_;
  Eigen::Matrix3d r0_;
  Eigen::Vector3d t0_, e1_, e2_;
};

// Refines ref_from_target (unit translation) on the rays whose angular epipolar error is below
// inlier_rad, twice (the refined model re-selects its inliers).
Eigen::Isometry3d RefineEpipolar(const Points3d& ref_rays, const Points3d& target_rays,
                                 const Eigen::Isometry3d& start, const EpipolarOptions& options) {
  Eigen::Isometry3d pose = start;
  for (int round = 0; round < 2; ++round) {
    Points3d a, b;
    for (size_t i = 0; i < ref_rays.size(); ++i) {
      if (ref_rays[i].z() < options.min_ray_z || target_rays[i].z() < options.min_ray_z) continue;
      const double e = std::abs(EpipolarAngleError(ref_rays[i], target_rays[i], pose));
      if (e > options.refine_inlier_rad) continue;
      a.push_back(ref_rays[i]);
      b.push_back(target_rays[i]);
    }
    if (static_cast<int>(a.size()) < options.min_points) break;
    auto callback = cv::makePtr<EpipolarRefinement>(a, b, pose);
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

namespace {

// RANSAC iterations that draw at least one all-inlier minimal set of sample_size with
// probability confidence when a fraction inlier_fraction of the candidates are inliers, capped
// at max_iterations.
int RequiredIterations(double confidence, double inlier_fraction, int sample_size, int max_iterations) {
  const double all_inlier = std::pow(std::clamp(inlier_fraction, 0.0, 1.0), sample_size);
  if (all_inlier <= 0.0) return max_iterations;
  if (all_inlier >= 1.0) return 1;
  const double n = std::ceil(std::log(1.0 - confidence) / std::log(1.0 - all_inlier));
  return static_cast<int>(std::clamp(n, 1.0, static_cast<double>(max_iterations)));
}

// Angular distance (radians) of the target ray b from the epipolar plane of the reference ray a
// under the essential matrix e (b^T E a = 0, normalised coordinates).
double EssentialAngleError(const Eigen::Matrix3d& e, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d n = e * a;
  const double len = n.norm() * b.norm();
  if (len < 1e-12) return 0.0;
  return std::abs(std::asin(std::clamp(b.dot(n) / len, -1.0, 1.0)));
}

}  // namespace

absl::StatusOr<EpipolarMotion> EstimateEpipolarMotion(const Points3d& ref_rays,
                                                      const Points3d& target_rays,
                                                      const EpipolarOptions& options,
                                                      EpipolarRansacSummary* summary) {
  EpipolarRansacSummary local;
  EpipolarRansacSummary& sum = summary ? *summary : local;
  sum = EpipolarRansacSummary{};
  if (auto s = options.Validate(); !s.ok()) return s;
  if (ref_rays.size() != target_rays.size()) return absl::InvalidArgumentError("ray lists differ in size");
  constexpr int kSampleSize = 5;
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
  const int n = static_cast<int>(p1.size());
  sum.candidates = n;
  sum.min_inlier_fraction =
      std::pow(1.0 - std::pow(1.0 - options.confidence, 1.0 / options.ransac_max_iterations), 1.0 / kSampleSize);
  if (n < options.min_points) {
    sum.failure = MotionFailure::kTooFewEpipolarInliers;
    return absl::FailedPreconditionError("too few rays for the epipolar motion");
  }
  // The candidates' rays, unit length, for the angular score.
  std::vector<Eigen::Vector3d> a(n), b(n);
  for (int k = 0; k < n; ++k) {
    a[k] = ref_rays[index[k]].normalized();
    b[k] = target_rays[index[k]].normalized();
  }
  std::mt19937 rng(static_cast<std::mt19937::result_type>(options.ransac_seed));
  std::uniform_int_distribution<int> pick(0, n - 1);
  const double thr2 = options.ransac_threshold * options.ransac_threshold;
  const cv::Mat identity = cv::Mat::eye(3, 3, CV_64F);
  std::vector<cv::Point2d> s1(kSampleSize), s2(kSampleSize);
  std::vector<uint8_t> mask(n, 0), trial_mask(n, 0);
  double best_cost = std::numeric_limits<double>::infinity();
  cv::Mat best_e;
  int required = options.ransac_max_iterations;
  while (sum.iterations < required) {
    ++sum.iterations;
    int sample[kSampleSize];
    for (int k = 0; k < kSampleSize; ++k) {
      bool fresh;
      do {
        sample[k] = pick(rng);
        fresh = std::find(sample, sample + k, sample[k]) == sample + k;
      } while (!fresh);
      s1[k] = p1[sample[k]];
      s2[k] = p2[sample[k]];
    }
    // On exactly 5 points findEssentialMat runs only the 5-point solver: its up to 10 solutions,
    // stacked as 3 x 3 blocks.
    const cv::Mat solutions = cv::findEssentialMat(s1, s2, identity, cv::RANSAC, options.confidence,
                                                   options.ransac_threshold, 1);
    for (int m = 0; m + 3 <= solutions.rows; m += 3) {
      Eigen::Matrix3d e;
      cv::cv2eigen(solutions.rowRange(m, m + 3), e);
      // MSAC cost (errors capped at the threshold).
      double cost = 0.0;
      int inliers = 0;
      for (int k = 0; k < n && cost < best_cost; ++k) {
        const double err = EssentialAngleError(e, a[k], b[k]);
        const bool in = err * err < thr2;
        trial_mask[k] = in ? 1 : 0;
        inliers += in ? 1 : 0;
        cost += in ? err * err : thr2;
      }
      if (cost >= best_cost) continue;
      best_cost = cost;
      solutions.rowRange(m, m + 3).copyTo(best_e);
      mask.swap(trial_mask);
      sum.inliers = inliers;
      sum.inlier_fraction = static_cast<double>(inliers) / n;
      required = RequiredIterations(options.confidence, sum.inlier_fraction, kSampleSize,
                                    options.ransac_max_iterations);
    }
  }
  sum.required_iterations = required;
  if (best_e.empty() || sum.inliers < options.min_points) {
    sum.failure = MotionFailure::kTooFewEpipolarInliers;
    return absl::FailedPreconditionError("too few RANSAC inliers for the epipolar motion");
  }
  if (sum.inlier_fraction < sum.min_inlier_fraction) {
    sum.failure = MotionFailure::kInlierFractionTooLow;
    return absl::FailedPreconditionError("RANSAC inlier fraction too low for its iteration cap");
  }
  cv::Mat r, t;
  cv::Mat cv_mask(n, 1, CV_8U, mask.data());
  const int good = cv::recoverPose(best_e, p1, p2, identity, r, t, cv_mask);
  if (good < options.min_points) {
    sum.failure = MotionFailure::kTooFewEpipolarInliers;
    return absl::FailedPreconditionError("too few points in front");
  }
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
    for (int k = 0; k < n; ++k) inlier[index[k]] = cv_mask.at<uint8_t>(k) != 0;
  }
  auto out = FinishEpipolar(ref_rays, target_rays, pose, std::move(inlier), options);
  if (!out.ok())
    sum.failure = out.status().code() == absl::StatusCode::kOutOfRange ? MotionFailure::kParallaxTooSmall
                                                                       : MotionFailure::kTooFewEpipolarInliers;
  return out;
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

std::optional<EpipolarUncertainty> EpipolarPoseUncertainty(const Points3d& ref_rays,
                                                           const Points3d& target_rays,
                                                           const Eigen::Isometry3d& pose,
                                                           const EpipolarOptions& options) {
  if (ref_rays.size() != target_rays.size() || !pose.matrix().allFinite() ||
      pose.translation().norm() < 1e-12) {
    return std::nullopt;
  }
  EpipolarUncertainty out;
  Points3d a, b;
  double sum2 = 0.0;
  for (size_t i = 0; i < ref_rays.size(); ++i) {
    if (ref_rays[i].z() < options.min_ray_z || target_rays[i].z() < options.min_ray_z) continue;
    ++out.usable_rays;
    const double e = EpipolarAngleError(ref_rays[i], target_rays[i], pose);
    if (std::abs(e) > options.refine_inlier_rad) continue;
    a.push_back(ref_rays[i]);
    b.push_back(target_rays[i]);
    sum2 += e * e;
  }
  out.inliers = static_cast<int>(a.size());
  if (out.inliers < options.min_points) return std::nullopt;
  const EpipolarRefinement model(a, b, pose);
  cv::Mat x = cv::Mat::zeros(5, 1, CV_64F), err, jac;
  model.compute(x, err, jac);
  Eigen::Matrix<double, 5, 5> jtj = Eigen::Matrix<double, 5, 5>::Zero();
  for (int i = 0; i < jac.rows; ++i) {
    const Eigen::Map<const Eigen::Matrix<double, 1, 5>> row(jac.ptr<double>(i));
    jtj += row.transpose() * row;
  }
  const Eigen::LDLT<Eigen::Matrix<double, 5, 5>> ldlt(jtj);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 1e-12 * ldlt.vectorD().maxCoeff()))
    return std::nullopt;
  // The rays' own scatter, with the 5 parameters' degrees of freedom taken out.
  const double sigma2 = sum2 / std::max(1, out.inliers - 5);
  const Eigen::Matrix<double, 5, 5> covariance =
      sigma2 * ldlt.solve(Eigen::Matrix<double, 5, 5>::Identity());
  out.rotation_sigma_rad = std::sqrt(std::max(0.0, covariance.topLeftCorner<3, 3>().trace()));
  out.direction_sigma_rad = std::sqrt(std::max(0.0, covariance.bottomRightCorner<2, 2>().trace()));
  return out;
}

}  // namespace haustra
