// The epipolar motion: rotation and translation direction from unit-ray correspondences
// (RANSAC and LM refinement, refinement from start poses, the translation's sign).
#include <algorithm>
#include <cstdio>
#include <cmath>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/common/geometry.h"
#include "core/pipeline/epipolar.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Unit rays of points on a tube wall (radius 15 mm, 20-150 mm ahead, as in a colon) seen from
// the reference camera and from a target camera at ref_from_target, with angular noise (rad)
// and a fraction of gross outliers (wrong flow).
// Outliers: the target ray moved by (0.05, -0.04, 0) (one systematic mismatch), or with
// random_outliers by a random offset of 0.02-0.1 rad in a random direction (gross flow errors).
void TubeRays(const Eigen::Isometry3d& ref_from_target, double noise_rad, double outlier_fraction,
              Points3d* ref_rays, Points3d* target_rays, bool random_outliers = false) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> z(20.0, 150.0), az(0.0, 2 * kPi), u(0.0, 1.0), size(0.02, 0.1);
  std::normal_distribution<double> noise(0.0, noise_rad);
  auto jitter = [&](const Eigen::Vector3d& r) {
    return (r + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))).normalized();
  };
  for (int i = 0; i < 400; ++i) {
    const double a = az(rng);
    const Eigen::Vector3d x(15.0 * std::cos(a), 15.0 * std::sin(a), z(rng));
    Eigen::Vector3d b = (ref_from_target.inverse() * x).normalized();
    if (u(rng) < outlier_fraction) {
      if (random_outliers) {
        const double d = az(rng), len = size(rng);
        b = (b + len * Eigen::Vector3d(std::cos(d), std::sin(d), 0.0)).normalized();
      } else {
        b = (b + Eigen::Vector3d(0.05, -0.04, 0.0)).normalized();
      }
    }
    ref_rays->push_back(jitter(x.normalized()));
    target_rays->push_back(jitter(b));
  }
}

TEST(EpipolarMotionTest, RecoversRotationAndTranslationDirectionFromNoisyRays) {
  // Xu et al.'s motion 3 over a few frames: (0.4, 0.8, 0) deg and 2 mm forward, 0.2 mm sideways.
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.4, 0.8, 0.0) * kPi / 180.0, Eigen::Vector3d(0.2, 0.0, 2.0));
  Points3d a, b;
  TubeRays(truth, 0.0005, 0.1, &a, &b);  // 0.06 px at f = 117 px; 10 % outliers
  EpipolarOptions refined;
  const auto est = EstimateEpipolarMotion(a, b, refined);
  ASSERT_TRUE(est.ok()) << est.status();
  const Eigen::Matrix3d r_err = truth.linear().transpose() * est->ref_from_target_unit.linear();
  EXPECT_LT(RotationAngleDeg(r_err), 0.03);  // 7.5 % of the 0.9 deg
  const double dir_err_deg = std::acos(std::clamp(
      est->ref_from_target_unit.translation().dot(truth.translation().normalized()), -1.0, 1.0)) * 180.0 / kPi;
  EXPECT_LT(dir_err_deg, 3.0);
  EXPECT_GT(est->inliers, 300);
  EXPECT_LT(est->rms_error_rad, 0.002);
  // The refinement on the unit sphere is at least as good as the RANSAC model alone.
  EpipolarOptions ransac_only;
  ransac_only.refine_iterations = 0;
  const auto raw = EstimateEpipolarMotion(a, b, ransac_only);
  ASSERT_TRUE(raw.ok()) << raw.status();
  EXPECT_LE(RotationAngleDeg(r_err),
            RotationAngleDeg(truth.linear().transpose() * raw->ref_from_target_unit.linear()) + 1e-3);
}

TEST(EpipolarMotionTest, EpipolarErrorIsZeroOnTheTruthAndTooLittleParallaxIsAnError) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.0, 1.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 2.0));
  Points3d a, b;
  TubeRays(truth, 0.0, 0.0, &a, &b);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(EpipolarAngleError(a[i], b[i], truth), 0.0, 1e-9);
  // A pure rotation: no translation direction, no epipolar motion.
  Points3d c, d;
  TubeRays(MakeIsometry(Eigen::Vector3d(0.0, 1.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 1e-4)),
           0.0002, 0.0, &c, &d);
  EXPECT_FALSE(EstimateEpipolarMotion(c, d, EpipolarOptions{}).ok());
  // Refined from a start, the rays fit the rotation but give no direction: OutOfRange, so that
  // the pipeline does not retry with a RANSAC that would fail too.
  const Eigen::Isometry3d start =
      MakeIsometry(Eigen::Vector3d(0.0, 1.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 1.0));
  const auto warm = RefineEpipolarFromStarts(c, d, {start}, EpipolarOptions{});
  ASSERT_FALSE(warm.ok());
  EXPECT_EQ(warm.status().code(), absl::StatusCode::kOutOfRange) << warm.status();
}

// The covariance of a pose: none without noise; it grows with the rays' noise and when the view
// narrows (a far, narrow view cannot tell a rotation from a sideways translation); a pose away
// from the rays' optimum keeps few inliers.
TEST(EpipolarMotionTest, PoseUncertaintyGrowsWithNoiseAndANarrowView) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.3, 0.5, 0.0) * kPi / 180.0, Eigen::Vector3d(0.2, 0.0, 2.0));
  Eigen::Isometry3d unit = truth;
  unit.translation().normalize();
  const EpipolarOptions options;
  // Tube-wall rays from z_min to 150 mm ahead, with angular noise (rad).
  const auto rays = [&](double z_min_mm, double noise_rad, Points3d* a, Points3d* b) {
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> z(z_min_mm, 150.0), az(0.0, 2 * kPi);
    std::normal_distribution<double> noise(0.0, noise_rad);
    for (int i = 0; i < 400; ++i) {
      const double t = az(rng);
      const Eigen::Vector3d x(15.0 * std::cos(t), 15.0 * std::sin(t), z(rng));
      const Eigen::Vector3d n(noise(rng), noise(rng), noise(rng));
      a->push_back(x.normalized());
      b->push_back(((truth.inverse() * x).normalized() + n).normalized());
    }
  };
  const auto sigma = [&](double z_min_mm, double noise_rad) {
    Points3d a, b;
    rays(z_min_mm, noise_rad, &a, &b);
    return EpipolarPoseUncertainty(a, b, unit, options);
  };
  const auto clean = sigma(20.0, 0.0);
  ASSERT_TRUE(clean.has_value());
  EXPECT_EQ(clean->usable_rays, 400);
  EXPECT_EQ(clean->inliers, 400);
  EXPECT_LT(clean->rotation_sigma_rad, 1e-9);
  EXPECT_LT(clean->direction_sigma_rad, 1e-9);
  const auto wide = sigma(20.0, 0.0005), noisier = sigma(20.0, 0.002), narrow = sigma(80.0, 0.0005);
  ASSERT_TRUE(wide && noisier && narrow);
  EXPECT_GT(wide->rotation_sigma_rad, 0.0);
  // sigma is linear in the noise: 4x the noise, 3-5x the sigma (the noise's samples differ).
  EXPECT_GT(noisier->rotation_sigma_rad, 3.0 * wide->rotation_sigma_rad);
  EXPECT_LT(noisier->rotation_sigma_rad, 5.0 * wide->rotation_sigma_rad);
  EXPECT_GT(narrow->rotation_sigma_rad, 2.0 * wide->rotation_sigma_rad);
  EXPECT_GT(narrow->direction_sigma_rad, wide->direction_sigma_rad);
  // 2 degrees off the truth, few rays agree with the pose.
  Points3d a, b;
  rays(20.0, 0.0005, &a, &b);
  const Eigen::Isometry3d off = unit * MakeIsometry(Eigen::Vector3d(0.0, 2.0, 0.0) * kPi / 180.0,
                                                    Eigen::Vector3d::Zero());
  const auto far = EpipolarPoseUncertainty(a, b, off, options);
  EXPECT_TRUE(!far || far->inliers < wide->inliers / 2);
  // No translation direction: no covariance of one.
  Eigen::Isometry3d pure = unit;
  pure.translation().setZero();
  EXPECT_FALSE(EpipolarPoseUncertainty(a, b, pure, options).has_value());
}

// Pure-noise correspondences (each target ray unrelated to its reference ray): the RANSAC stops
// at its iteration cap and says why there is no motion; no motion is made up.
TEST(EpipolarMotionTest, PureNoiseFailsWithAReasonWithinTheIterationCap) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.8, 0.8);
  Points3d a, b;
  for (int i = 0; i < 400; ++i) {
    a.push_back(Eigen::Vector3d(u(rng), u(rng), 1.0).normalized());
    b.push_back(Eigen::Vector3d(u(rng), u(rng), 1.0).normalized());
  }
  for (const int cap : {1, 25, 60}) {
    EpipolarOptions options;
    options.ransac_max_iterations = cap;
    EpipolarRansacSummary summary;
    const auto est = EstimateEpipolarMotion(a, b, options, &summary);
    EXPECT_FALSE(est.ok()) << "cap " << cap;
    EXPECT_EQ(est.status().code(), absl::StatusCode::kFailedPrecondition) << est.status();
    EXPECT_EQ(summary.iterations, cap);  // no model gets the confidence to stop earlier
    EXPECT_LE(summary.iterations, options.ransac_max_iterations);
    EXPECT_EQ(summary.candidates, 400);
    EXPECT_LT(summary.inlier_fraction, 0.2);
    EXPECT_TRUE(summary.failure == MotionFailure::kTooFewEpipolarInliers ||
                summary.failure == MotionFailure::kInlierFractionTooLow)
        << MotionFailureName(summary.failure);
  }
  // The least trusted inlier fraction follows from the cap and the confidence.
  EpipolarOptions options;
  EpipolarRansacSummary summary;
  (void)EstimateEpipolarMotion(a, b, options, &summary);
  EXPECT_NEAR(summary.min_inlier_fraction,
              std::pow(1.0 - std::pow(1.0 - options.confidence, 1.0 / options.ransac_max_iterations), 0.2), 1e-12);
  // Too few rays: the same typed failure before any iteration.
  const Points3d few_a(a.begin(), a.begin() + 10), few_b(b.begin(), b.begin() + 10);
  EXPECT_FALSE(EstimateEpipolarMotion(few_a, few_b, options, &summary).ok());
  EXPECT_EQ(summary.iterations, 0);
  EXPECT_EQ(summary.failure, MotionFailure::kTooFewEpipolarInliers);
}

// Rays with a moderate inlier fraction that the cap cannot trust: kInlierFractionTooLow, even
// though the true motion may be among the hypotheses; with a cap that can, the motion.
TEST(EpipolarMotionTest, AnInlierFractionBelowWhatTheCapCanTrustIsATypedFailure) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(1.0, 2.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 5.0));
  Points3d a, b;
  TubeRays(truth, 0.0003, 0.5, &a, &b, /*random_outliers=*/true);  // 50 % gross outliers
  EpipolarOptions tight;
  tight.ransac_max_iterations = 10;  // trusts inlier fractions >= 0.77 only
  EpipolarRansacSummary summary;
  const auto capped = EstimateEpipolarMotion(a, b, tight, &summary);
  ASSERT_FALSE(capped.ok());
  EXPECT_EQ(summary.failure, MotionFailure::kInlierFractionTooLow) << MotionFailureName(summary.failure);
  EXPECT_EQ(summary.iterations, 10);
  EXPECT_GT(summary.min_inlier_fraction, 0.7);
  EpipolarOptions enough;
  enough.ransac_max_iterations = 300;  // trusts >= 0.47
  const auto est = EstimateEpipolarMotion(a, b, enough, &summary);
  ASSERT_TRUE(est.ok()) << est.status() << " " << MotionFailureName(summary.failure);
  EXPECT_EQ(summary.failure, MotionFailure::kNone);
  EXPECT_LT(summary.iterations, 300);  // the adaptive count stopped it below the cap
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()), 0.1);  // of 2.2 deg
}

// A clean case needs few iterations: the adaptive count from the inlier fraction stops the
// RANSAC long before the cap, and the motion is the truth.
TEST(EpipolarMotionTest, CleanRaysStopTheRansacEarlyWithTheTruth) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.4, 0.8, 0.0) * kPi / 180.0, Eigen::Vector3d(0.2, 0.0, 2.0));
  Points3d a, b;
  TubeRays(truth, 0.0002, 0.0, &a, &b);
  EpipolarOptions options;
  EpipolarRansacSummary summary;
  const auto est = EstimateEpipolarMotion(a, b, options, &summary);
  ASSERT_TRUE(est.ok()) << est.status();
  EXPECT_EQ(summary.failure, MotionFailure::kNone);
  EXPECT_GT(summary.inlier_fraction, 0.9);
  EXPECT_LE(summary.iterations, 10);
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()), 0.03);
  EXPECT_GT(est->ref_from_target_unit.translation().dot(truth.translation().normalized()),
            std::cos(3.0 * kPi / 180.0));
}

// A ring of radius r (mm) around the z axis at depth z, n points; open rings cover 3/4 of it.
TEST(EpipolarMotionTest, RefinementFromAPerturbedStartRecoversTheTruth) {
  // The start (e.g. the 3D-3D Omega) is 0.1 deg and 3 deg of translation direction off.
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.0, 2.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 5.0));
  Points3d a, b;
  TubeRays(truth, 0.0003, 0.0, &a, &b);  // no outliers: a least-squares refinement, not RANSAC
  const Eigen::Isometry3d start =
      MakeIsometry(Eigen::Vector3d(0.06, 2.06, -0.05) * kPi / 180.0, Eigen::Vector3d(0.26, 0.0, 5.0));
  EpipolarOptions options;
  options.refine_iterations = 10;
  options.refine_inlier_rad = 0.01;
  const Eigen::Isometry3d est = RefineEpipolarMotion(a, b, start, options);
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est.linear()), 0.02);  // reaches 0.007
  EXPECT_GT(est.translation().dot(truth.translation().normalized()), std::cos(1.0 * kPi / 180.0));
}

// The epipolar error is the same for t and -t: a refinement started forwards on a backward
// motion ends at -t (the mirror minimum), and the cheirality check of RefineEpipolarFromStarts
// gives back the sign that puts the points in front of both cameras.
TEST(EpipolarMotionTest, BackwardMotionFromAForwardStartGetsTheTranslationSign) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.0, 0.3, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, -5.0));
  Points3d a, b;
  TubeRays(truth, 0.0003, 0.0, &a, &b);
  const Eigen::Isometry3d forward = MakeIsometry(Eigen::Vector3d::Zero(), Eigen::Vector3d(0.0, 0.0, 1.0));
  EpipolarOptions options;
  options.refine_iterations = 10;
  options.refine_inlier_rad = 0.01;
  const Eigen::Vector3d truth_dir = truth.translation().normalized();
  EXPECT_LT(RefineEpipolarMotion(a, b, forward, options).translation().dot(truth_dir), -0.99);  // mirrored
  const auto est = RefineEpipolarFromStarts(a, b, {forward}, options);
  ASSERT_TRUE(est.ok()) << est.status();
  EXPECT_GT(est->ref_from_target_unit.translation().dot(truth_dir), std::cos(1.0 * kPi / 180.0));
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()), 0.02);
}

TEST(EpipolarMotionTest, RefinementFromStartsPicksTheBestStartAndResistsOutliers) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(1.0, 2.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 5.0));
  Points3d a, b;
  TubeRays(truth, 0.0003, 0.2, &a, &b, /*random_outliers=*/true);  // 20 % gross outliers
  EpipolarOptions options;
  options.refine_iterations = 5;
  // A close start (the previous frame's motion) and a poor one (1 deg and 20 deg off): the close
  // one wins, and the outliers are not among the inliers.
  const Eigen::Isometry3d close =
      MakeIsometry(Eigen::Vector3d(1.1, 1.9, 0.05) * kPi / 180.0, Eigen::Vector3d(0.3, 0.0, 5.0));
  const Eigen::Isometry3d poor =
      MakeIsometry(Eigen::Vector3d(0.0, 2.5, 0.8) * kPi / 180.0, Eigen::Vector3d(1.8, 0.0, 5.0));
  const auto est = RefineEpipolarFromStarts(a, b, {poor, close}, options);
  ASSERT_TRUE(est.ok()) << est.status();
  std::printf("from starts: rotation error %.4f deg, %d inliers\n",
              RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()), est->inliers);
  // As good as the RANSAC on the same rays, at a few LM runs' cost.
  const auto ransac = EstimateEpipolarMotion(a, b, options);
  ASSERT_TRUE(ransac.ok()) << ransac.status();
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()),
            RotationAngleDeg(truth.linear().transpose() * ransac->ref_from_target_unit.linear()) + 0.01);
  EXPECT_GT(est->ref_from_target_unit.translation().dot(truth.translation().normalized()),
            std::cos(2.0 * kPi / 180.0));
  EXPECT_GT(est->inliers, 280);  // of the ~320 true correspondences
  EXPECT_LT(est->inliers, 340);  // the ~80 outliers (0.02-0.1 rad off) are mostly not inliers
  // The refinement from the poor start alone, without the wide stage, stays farther from the
  // truth: only a few rays are within 0.23 deg of it.
  EpipolarOptions narrow = options;
  narrow.start_inlier_factor = 1.0;
  const Eigen::Isometry3d from_poor = RefineEpipolarMotion(a, b, poor, narrow);
  EXPECT_GT(RotationAngleDeg(truth.linear().transpose() * from_poor.linear()),
            RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()));
  // No start, or ones that are not poses: an error, not a motion.
  EXPECT_FALSE(RefineEpipolarFromStarts(a, b, {}, options).ok());
  Eigen::Isometry3d no_direction = Eigen::Isometry3d::Identity();
  no_direction.translation().setZero();
  EXPECT_FALSE(RefineEpipolarFromStarts(a, b, {no_direction}, options).ok());
  EpipolarOptions bad = options;
  bad.start_inlier_factor = 0.5;
  EXPECT_FALSE(RefineEpipolarFromStarts(a, b, {close}, bad).ok());
}

}  // namespace
}  // namespace haustra
