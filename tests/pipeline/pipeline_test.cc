// Geometric stages (back-projection, brightness depth, flow, label registry, motion) on synthetic
// geometry with known truth, and the assembled pipelines on rendered phantom sequences.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/common/camera.h"
#include "core/common/geometry.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/depth.h"
#include "core/pipeline/flow.h"
#include "core/pipeline/motion.h"
#include "core/pipeline/registry.h"
#include "core/pipeline/tracks.h"
#include "core/pipeline/reconstructor.h"
#include "core/eval/metrics.h"
#include "core/io/sequence.h"
#include "core/synth/phantom.h"
#include "core/synth/sequence_writer.h"
#include "core/synth/trajectory.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<Eigen::Vector2d> Circle(const Eigen::Vector2d& c, double r, double spacing_px = 2.0,
                                    double start_rad = 0.0, double span_rad = 2 * kPi) {
  std::vector<Eigen::Vector2d> pts;
  const int n = std::max(8, static_cast<int>(span_rad * r / spacing_px));
  for (int i = 0; i < n; ++i) {
    const double a = start_rad + span_rad * i / n;
    pts.emplace_back(c.x() + r * std::cos(a), c.y() + r * std::sin(a));
  }
  return pts;
}

cv::Mat ConstantFlow(cv::Size size, double dx, double dy) {
  return cv::Mat(size, CV_32FC2, cv::Scalar(dx, dy));
}

// ---------------------------------------------------------------- EstimateMotion (Eq. 10-12)

Points3d Ring(const Eigen::Vector3d& centre, double radius, int n, double wobble = 0.0) {
  Points3d pts;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * kPi * i / n;
    const double r = radius * (1.0 + wobble * std::sin(3 * a));
    pts.emplace_back(centre.x() + r * std::cos(a), centre.y() + r * std::sin(a), centre.z() + 2.0 * std::cos(2 * a));
  }
  return pts;
}

TEST(MotionTest, RecoversAKnownRigidMotionDespiteNoiseAndOutliers) {
  // Three folds ahead of the camera (mm), target camera moved 5 mm forward, 1 mm sideways, and
  // rotated 3 degrees about y and 1 about x.
  Points3d q;
  for (const auto& ring : {Ring({2, 1, 40}, 14, 120, 0.1), Ring({3, 0, 60}, 12, 120, 0.15), Ring({4, -1, 85}, 10, 120, 0.1)})
    q.insert(q.end(), ring.begin(), ring.end());
  const Eigen::Isometry3d ref_from_target =
      MakeIsometry(Eigen::Vector3d(1.0, 3.0, 0.0) * kPi / 180.0, Eigen::Vector3d(1.0, 0.0, 5.0));
  std::mt19937 noise_rng(3);
  std::normal_distribution<double> noise(0.0, 0.3);
  Points3d p;
  for (const auto& x : q) p.push_back(ref_from_target.inverse() * x + Eigen::Vector3d(noise(noise_rng), noise(noise_rng), noise(noise_rng)));
  // 20 % gross outliers (wrong correspondences).
  std::uniform_int_distribution<int> any(0, static_cast<int>(q.size()) - 1);
  for (size_t i = 0; i < p.size(); i += 5) p[i] = p[any(noise_rng)] + Eigen::Vector3d(0, 0, 8);
  std::mt19937 rng(1);
  const auto est = EstimateMotion(q, p, MotionOptions{}, rng);
  ASSERT_TRUE(est.ok()) << est.status();
  const Eigen::Isometry3d err = ref_from_target.inverse() * est->ref_from_target;
  EXPECT_LT(err.translation().norm(), 0.25);         // mm; 0.3 mm noise over 288 inliers
  EXPECT_LT(RotationAngleDeg(err.linear()), 0.25);   // deg
  EXPECT_NEAR(est->inliers, static_cast<int>(q.size() * 4 / 5), q.size() / 20);
  EXPECT_LT(est->rms_residual, 0.3 * std::sqrt(3.0) * 1.2);
  // Same seed, same result.
  std::mt19937 rng2(1);
  const auto again = EstimateMotion(q, p, MotionOptions{}, rng2);
  EXPECT_TRUE(again->ref_from_target.isApprox(est->ref_from_target));
}

TEST(MotionTest, TooFewPointsIsAnError) {
  std::mt19937 rng(1);
  Points3d q = Ring({0, 0, 50}, 10, 5);
  EXPECT_FALSE(EstimateMotion(q, q, MotionOptions{}, rng).ok());
  EXPECT_FALSE(EstimateMotion(q, Points3d(3), MotionOptions{}, rng).ok());
}

TEST(MotionTest, FlowGivesThePointCorrespondence) {
  // A ring and its image; target = same ring shifted 5 px in the image, reordered (starts elsewhere).
  const auto ref_px = Circle({160, 160}, 50);
  Points3d ref_3d;
  for (size_t i = 0; i < ref_px.size(); ++i) ref_3d.emplace_back(static_cast<double>(i), 0, 0);
  std::vector<Eigen::Vector2d> tgt_px;
  Points3d tgt_3d;
  const size_t n = ref_px.size();
  for (size_t k = 0; k < n; ++k) {
    const size_t i = (k + 17) % n;
    tgt_px.push_back(ref_px[i] + Eigen::Vector2d(5, 0));
    tgt_3d.emplace_back(static_cast<double>(i), 0, 0);
  }
  Points3d q, p;
  FoldCorrespondences(ref_px, ref_3d, std::vector<bool>(n, true), tgt_px, tgt_3d,
                      std::vector<bool>(n, true), ConstantFlow({320, 320}, 5, 0),
                      CorrespondenceOptions{.max_distance_px = 2.0, .flow_offset_px = 2.0, .lumen_px = {160, 160}}, &q, &p);
  ASSERT_EQ(q.size(), n);
  for (size_t i = 0; i < n; ++i) EXPECT_NEAR(q[i].x(), p[i].x(), 1e-9);
}

TEST(MotionTest, BestOmegaKeepsTheLeastResidual) {
  BestOmega best;
  MotionEstimate a, b, c;
  a.rms_residual = 2.0;
  b.rms_residual = 1.0;
  b.ref_from_target.translation() = Eigen::Vector3d(1, 2, 3);
  c.rms_residual = 1.5;
  EXPECT_TRUE(best.Offer(1, a));
  EXPECT_TRUE(best.Offer(2, b));
  EXPECT_FALSE(best.Offer(3, c));
  EXPECT_EQ(best.frame_index, 2);
  EXPECT_TRUE(best.ref_from_target.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
}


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
  EXPECT_NEAR(est->ref_from_target_unit.translation().norm(), 1.0, 1e-9);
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
  // the pipeline does not retry with a RANSAC that would fail too, after 70-200 ms.
  const Eigen::Isometry3d start =
      MakeIsometry(Eigen::Vector3d(0.0, 1.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 1.0));
  const auto warm = RefineEpipolarFromStarts(c, d, {start}, EpipolarOptions{});
  ASSERT_FALSE(warm.ok());
  EXPECT_EQ(warm.status().code(), absl::StatusCode::kOutOfRange) << warm.status();
}


// A ring of radius r (mm) around the z axis at depth z, n points; open rings cover 3/4 of it.
RegisteredFold RingFold(int label, double z, double r, bool closed) {
  RegisteredFold f;
  f.label = label;
  f.closed = closed;
  const int n = 90;
  const double span = closed ? 2 * kPi : 1.5 * kPi;
  for (int i = 0; i < n; ++i) {
    const double a = span * i / n;
    f.points_world_mm.emplace_back(r * std::cos(a), r * std::sin(a), z);
  }
  return f;
}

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
  EXPECT_NEAR(est.translation().norm(), 1.0, 1e-9);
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

TEST(EpipolarMotionTest, CauchyRefinementFromStartsPicksTheBestStartAndResistsOutliers) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(1.0, 2.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 5.0));
  Points3d a, b;
  TubeRays(truth, 0.0003, 0.2, &a, &b, /*random_outliers=*/true);  // 20 % gross outliers
  EpipolarOptions options;
  options.cauchy_rounds = 2;
  options.refine_iterations = 5;
  // A close start (the previous frame's motion) and a poor one (1 deg and 20 deg off): the close
  // one wins, and the outliers are not among the inliers.
  const Eigen::Isometry3d close =
      MakeIsometry(Eigen::Vector3d(1.1, 1.9, 0.05) * kPi / 180.0, Eigen::Vector3d(0.3, 0.0, 5.0));
  const Eigen::Isometry3d poor =
      MakeIsometry(Eigen::Vector3d(0.0, 2.5, 0.8) * kPi / 180.0, Eigen::Vector3d(1.8, 0.0, 5.0));
  const auto est = RefineEpipolarFromStarts(a, b, {poor, close}, options);
  ASSERT_TRUE(est.ok()) << est.status();
  // As good as the RANSAC on the same rays (0.049 deg here; this reaches 0.051), at a few LM
  // runs' cost.
  const auto ransac = EstimateEpipolarMotion(a, b, options);
  ASSERT_TRUE(ransac.ok()) << ransac.status();
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()),
            RotationAngleDeg(truth.linear().transpose() * ransac->ref_from_target_unit.linear()) + 0.01);
  EXPECT_GT(est->ref_from_target_unit.translation().dot(truth.translation().normalized()),
            std::cos(2.0 * kPi / 180.0));
  EXPECT_GT(est->inliers, 280);  // of the ~320 true correspondences
  EXPECT_LT(est->inliers, 340);  // the ~80 outliers (0.02-0.1 rad off) are mostly not inliers
  // The hard-threshold refinement from the poor start alone stays far from the truth: only a
  // few rays are within 0.23 deg of it.
  EpipolarOptions hard;
  hard.refine_iterations = 5;
  const Eigen::Isometry3d from_poor = RefineEpipolarMotion(a, b, poor, hard);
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

// A textured image (blurred noise, as the faint vessels of the mucosa) shifted by a sub-pixel
// amount per frame.
cv::Mat ShiftedTexture(const cv::Mat& base, double dx, double dy) {
  cv::Mat out;
  const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, dx, 0, 1, dy);
  cv::warpAffine(base, out, m, base.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  return out;
}

TEST(FeatureTracksTest, CarriesCornersAlongAShiftedTextureFrameByFrame) {
  cv::Mat noise(200, 200, CV_8UC1);
  cv::RNG rng(3);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::Mat base;
  cv::GaussianBlur(noise, base, cv::Size(), 2.0);
  cv::normalize(base, base, 30, 220, cv::NORM_MINMAX);
  const cv::Mat mask(base.size(), CV_8UC1, cv::Scalar(255));
  TrackOptions options;
  options.max_features = 100;
  FeatureTracks tracks(options);
  tracks.Reset(base, mask);
  const int detected = tracks.size();
  EXPECT_GT(detected, 50);
  const double step_x = 0.7, step_y = -0.4;  // px per frame
  for (int k = 1; k <= 12; ++k) tracks.Track(ShiftedTexture(base, k * step_x, k * step_y));
  EXPECT_GT(tracks.size(), detected * 8 / 10);  // few lost (those shifted off the border)
  std::vector<double> err;
  for (int i = 0; i < tracks.size(); ++i) {
    const cv::Point2f d = tracks.current_px()[i] - tracks.reference_px()[i];
    err.push_back(std::hypot(d.x - 12 * step_x, d.y - 12 * step_y));
  }
  std::nth_element(err.begin(), err.begin() + err.size() / 2, err.end());
  EXPECT_LT(err[err.size() / 2], 0.1);  // 8.4 px in all, tracked to a tenth of a pixel
  // A frame that is not the texture (the view lost) loses the tracks instead of inventing them.
  tracks.Track(cv::Mat(base.size(), CV_8UC1, cv::Scalar(128)));
  EXPECT_LT(tracks.size(), detected / 2);
}

TEST(FeatureTracksTest, OptionsAreValidated) {
  EXPECT_TRUE(TrackOptions{}.Validate().ok());
  TrackOptions bad;
  bad.max_features = 2;
  EXPECT_FALSE(bad.Validate().ok());
  bad = TrackOptions{};
  bad.max_forward_backward_px = 0.0;
  EXPECT_FALSE(bad.Validate().ok());
  BamOptions bam;
  bam.tracks.window_fraction = 0.0;
  EXPECT_FALSE(bam.Validate().ok());
}

// A ring of radius 20 mm at 80 mm seen from the origin by 10 frames whose brightness depth
// errs around the ring (x (1 + 0.12 sin(2 az + phase)), a slant error that differs per frame,
// plus noise), each point kept on its ray.
std::vector<FoldObservation> RingObservationsWithDepthError() {
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.02);
  std::vector<FoldObservation> out;
  for (int k = 0; k < 10; ++k) {
    FoldObservation o;
    o.frame_index = k;
    o.closed = true;
    for (int i = 0; i < 180; ++i) {
      const double az = 2 * kPi * i / 180;
      const Eigen::Vector3d p(20.0 * std::cos(az), 20.0 * std::sin(az), 80.0);
      o.points_world_mm.push_back(p * (1.0 + 0.12 * std::sin(2 * az + 0.3 * k) + noise(rng)));
    }
    out.push_back(std::move(o));
  }
  return out;
}

TEST(FuseFoldTest, PlanarRingsTakeTheRaysOfTheRidgeAndTheDepthOfItsPlane) {
  const auto observations = RingObservationsWithDepthError();
  const double truth_mm = 2 * kPi * 20.0;
  FusionOptions planar;
  ASSERT_TRUE(planar.planar_rings);  // the default
  const RegisteredFold a = FuseFold(3, observations, planar);
  ASSERT_TRUE(a.closed);
  EXPECT_EQ(a.label, 3);
  EXPECT_EQ(a.observations, 10);
  // On the plane z = const, at the true rays: the true circumference (the plane's depth is the
  // median, here within ~1 % of 80 mm).
  for (const auto& p : a.points_world_mm) EXPECT_NEAR(p.z(), 80.0, 1.5);
  EXPECT_NEAR(a.circumference_mm, truth_mm, 0.02 * truth_mm);
  // The same observations without: the depth error around the ring makes it wavy and long.
  FusionOptions as_observed;
  as_observed.planar_rings = false;
  const RegisteredFold b = FuseFold(3, observations, as_observed);
  EXPECT_GT(b.circumference_mm, 1.05 * truth_mm);
}

TEST(DropDoubledRingsTest, KeepsOneRingPerFoldAndFoldsThatStandApart) {
  // Folds 25 mm apart at a 17 mm radius (1.5 radii), and a second, open edge 5 mm in front of
  // the second fold (0.3 radii): one fold seen twice.
  std::vector<RegisteredFold> folds = {RingFold(1, 35, 17, true), RingFold(2, 60, 17, true),
                                       RingFold(3, 55, 17.5, false), RingFold(4, 85, 17, true)};
  const auto kept = DropDoubledRings(folds, {0.05, 0.05, 0.02, 0.05}, 0.4);
  ASSERT_EQ(kept.size(), 3u);
  EXPECT_EQ(kept[0].label, 1);
  EXPECT_EQ(kept[1].label, 2);  // the closed ring wins over the open one
  EXPECT_EQ(kept[2].label, 4);
  // Among closed rings the one whose observations agree best (least residual) stays.
  const auto closed = DropDoubledRings({RingFold(5, 60, 17, true), RingFold(6, 57, 17, true)}, {0.08, 0.03}, 0.4);
  ASSERT_EQ(closed.size(), 1u);
  EXPECT_EQ(closed[0].label, 6);
  // 0 disables the test.
  EXPECT_EQ(DropDoubledRings(folds, {}, 0.0).size(), folds.size());
}


// ---------------------------------------------------------------- Reconstructor API

Camera PhantomCamera() { return *synth::DefaultCamera(320, 320); }

TEST(ReconstructorTest, KnowsItsPipelinesAndRejectsOthers) {
  EXPECT_THAT(PipelineNames(), ::testing::UnorderedElementsAre("bam", "single-frame"));
  for (const auto& name : PipelineNames()) {
    auto rec = MakeReconstructor(name, PhantomCamera(), LightCalibration{}, PipelineOptions{});
    ASSERT_TRUE(rec.ok()) << name << ": " << rec.status();
    EXPECT_EQ((*rec)->pipeline_name(), name);
  }
  auto bad = MakeReconstructor("sfm", PhantomCamera(), LightCalibration{}, PipelineOptions{});
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  PipelineOptions wrong_depth;
  wrong_depth.depth_model = "shading";
  EXPECT_EQ(MakeReconstructor("bam", PhantomCamera(), {}, wrong_depth).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ReconstructorTest, BadFramesGiveAStatusAndTheSessionGoesOn) {
  for (const auto& name : PipelineNames()) {
    auto rec = *MakeReconstructor(name, PhantomCamera(), LightCalibration{}, PipelineOptions{});
    // Wrong size or type: an error, not a result.
    EXPECT_EQ(rec->ProcessFrame({cv::Mat(100, 100, CV_8UC1, cv::Scalar(80)), 0, 0.0}).status().code(),
              absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(rec->ProcessFrame({cv::Mat(320, 320, CV_16UC1, cv::Scalar(80)), 0, 0.0}).status().code(),
              absl::StatusCode::kInvalidArgument);
    // Black, saturated and featureless frames: a result that says so.
    int64_t index = 0;
    for (const cv::Scalar& value : {cv::Scalar(0), cv::Scalar(255), cv::Scalar(90)}) {
      auto r = rec->ProcessFrame({cv::Mat(320, 320, CV_8UC1, value), index, index * 0.2});
      ASSERT_TRUE(r.ok()) << r.status();
      EXPECT_TRUE(r->status == FrameStatus::kBadImage || r->status == FrameStatus::kNoLumen) << FrameStatusName(r->status);
      EXPECT_FALSE(r->has_pose);
      EXPECT_TRUE(r->contours.empty());
      ++index;
    }
    // Noise without structure.
    cv::Mat noise(320, 320, CV_8UC3);
    cv::randu(noise, 0, 255);
    auto r = rec->ProcessFrame({noise, index++, 1.0});
    ASSERT_TRUE(r.ok());
    EXPECT_NE(r->status, FrameStatus::kOk);
    // Out of order.
    EXPECT_EQ(rec->ProcessFrame({noise, 0, 0.0}).status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_TRUE(rec->Model().trajectory.empty());
  }
}

// ---------------------------------------------------------------- Pipelines on the phantom

// The phantom (default options) along a trajectory, seen by PhantomCamera(), noise on and
// JPEG 85: the frames (frame seeds frame_seed_base + i), the trajectory and the true fold rings.
struct RenderedPhantom {
  std::vector<cv::Mat> frames;
  synth::Trajectory trajectory;
  io::FoldSet folds;
};
absl::StatusOr<RenderedPhantom> RenderPhantom(const synth::TrajectoryOptions& to, int frame_seed_base) {
  synth::PhantomOptions po;
  po.parallel = true;
  auto phantom = synth::Phantom::Create(po);
  if (!phantom.ok()) return phantom.status();
  auto traj = synth::MakeTrajectory(to, phantom->centreline());
  if (!traj.ok()) return traj.status();
  const auto rays = synth::CameraRays::Create(PhantomCamera());
  if (!rays.ok()) return rays.status();
  RenderedPhantom out;
  for (size_t i = 0; i < traj->world_from_cam.size(); ++i) {
    auto f = phantom->Render(*rays, traj->world_from_cam[i], frame_seed_base + static_cast<int>(i));
    if (!f.ok()) return f.status();
    out.frames.push_back(synth::JpegRoundTrip(f->image, 85));
  }
  out.trajectory = *std::move(traj);
  out.folds = phantom->FoldRings(360);
  return out;
}

// A small version of the evaluation suite (tests/eval_suite.sh): 320 x 320, Xu et al.'s motion 1
// (5 mm forward, 2 deg yaw) over 20 frames, noise and JPEG on, scored by core/eval with the
// scale fitted on fold 0#. The bounds sit just above what the pipeline reaches today (each
// commented), so that a real regression (lost registration, broken depth, lost folds) fails.
class PhantomSessionTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    synth::TrajectoryOptions to;
    to.motion = "1";
    to.num_frames = 20;
    auto phantom = RenderPhantom(to, 1000);
    ASSERT_TRUE(phantom.ok()) << phantom.status();
    seq_ = new io::Sequence();
    seq_->camera = PhantomCamera();
    seq_->info.name = "phantom-m1-320";
    seq_->gt_poses.emplace();
    frames_ = new std::vector<cv::Mat>(std::move(phantom->frames));
    for (int i = 0; i < to.num_frames; ++i) {
      seq_->frames.push_back({i, phantom->trajectory.timestamps_s[i], ""});
      seq_->gt_poses->push_back({phantom->trajectory.timestamps_s[i], phantom->trajectory.world_from_cam[i]});
    }
    seq_->gt_folds = std::move(phantom->folds);
  }
  static void TearDownTestSuite() {
    delete seq_;
    delete frames_;
  }
  static eval::EvalReport Run(const std::string& pipeline, const std::string& depth_model,
                              const BamOptions* bam = nullptr) {
    PipelineOptions options;
    options.depth_model = depth_model;
    auto rec = bam != nullptr ? *MakeBamReconstructor(seq_->camera, LightCalibration{}, *bam)
                              : *MakeReconstructor(pipeline, seq_->camera, LightCalibration{}, options);
    for (size_t i = 0; i < frames_->size(); ++i) {
      auto r = rec->ProcessFrame({(*frames_)[i], static_cast<int64_t>(i), seq_->frames[i].timestamp_s});
      EXPECT_TRUE(r.ok()) << r.status();
    }
    const ReconstructionModel model = rec->Model();
    eval::Reconstruction out;
    out.metric_scale = model.metric_scale;
    for (const auto& p : model.trajectory) out.trajectory.push_back({p.timestamp_s, p.world_from_frame});
    out.folds.scale = "relative";
    for (const auto& f : model.folds) {
      io::Fold fold;
      fold.id = f.label;
      fold.points_world_mm = f.points_world_mm;
      fold.closed = f.closed;
      out.folds.folds.push_back(fold);
    }
    auto report = eval::Evaluate(*seq_, out);
    EXPECT_TRUE(report.ok()) << report.status();
    if (report.ok()) {
      // The figures the bounds below are set against.
      std::printf("%s %s: matched %d scored %d depth %.1f %% circ %.1f %% trans %.3f mm rot %.3f deg\n",
                  pipeline.c_str(), depth_model.c_str(), report->folds.matched, report->folds.scored_depth,
                  report->folds.depth_error_pct_mean, report->folds.circumference_error_pct_mean,
                  report->motion.translation_error_mm, report->motion.rotation_error_deg);
    }
    return report.ok() ? *report : eval::EvalReport{};
  }
  static io::Sequence* seq_;
  static std::vector<cv::Mat>* frames_;
};
io::Sequence* PhantomSessionTest::seq_ = nullptr;
std::vector<cv::Mat>* PhantomSessionTest::frames_ = nullptr;

TEST_F(PhantomSessionTest, BamRegistersEveryFrameAndMeasuresFoldsAndMotion) {
  const eval::EvalReport report = Run("bam", "near_light");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  // The near folds are found (the far ones crowd within the matching angle near the lumen).
  EXPECT_GE(report.folds.matched, 4);
  EXPECT_GE(report.folds.scored_depth, 3);
  EXPECT_LT(report.folds.depth_error_pct_mean, 10.0);            // reaches 8.4
  EXPECT_LT(report.folds.circumference_error_pct_mean, 7.0);     // reaches 4.9 (18.3 with
                                                                 // the rings as observed)
  // Motion over the 20 frames; absolute bounds.
  ASSERT_TRUE(report.motion.available);
  // Epipolar motion (the default): reaches 0.096 mm / 0.074 deg (the translation's length from
  // the matched contour rays, 0.27 mm from the flow rays: the test below; 12-frame pose
  // smoothing, 0.18 mm / 0.110 deg with 8). With the contour points and the whole grid in the
  // fit it reaches 0.15 / 0.061 (the test below): on this short, small motion (0.8 deg) the
  // fewer rays are noisier, while over the eval suite's 50 frames and on other phantoms leaving
  // out the rim and the ridges lowers the rotation error (BamOptions::epipolar_from_contours).
  // The 3D-3D Omega alone reached 0.71 mm / 0.49 deg.
  EXPECT_LT(report.motion.translation_error_mm, 0.13);
  EXPECT_LT(report.motion.rotation_error_deg, 0.09);
  EXPECT_GT(report.motion.t_est_mm.z(), 1.0);  // forward
}

// The translation's length triangulated on the flow rays (BamOptions::
// scale_from_matched_contours = false): DIS's short flow at the rim, where the near fold lies,
// shortens it; the same rotation.
TEST_F(PhantomSessionTest, BamTranslationLengthFromTheFlowRaysIsShorter) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.scale_from_matched_contours = false;
  const eval::EvalReport report = Run("bam", "near_light", &options);
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  ASSERT_TRUE(report.motion.available);
  EXPECT_GT(report.motion.translation_error_mm, 0.2);   // reaches 0.27 (0.096 matched)
  EXPECT_LT(report.motion.t_est_mm.norm(), report.motion.t_gt_mm.norm());  // too short
  EXPECT_LT(report.motion.rotation_error_deg, 0.09);    // reaches 0.074, as with the default
}

// A session's results depend on its own frames only, not on what other sessions ran before on
// the same thread (the server's workers interleave sessions): OpenCV's DIS keeps state from call
// to call, so each session owns its flow instances (FlowWorkspace).
TEST_F(PhantomSessionTest, BamResultsDoNotDependOnOtherSessions) {
  PipelineOptions options;
  auto alone = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  auto a = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  auto b = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  const int n = 8;
  for (int i = 0; i < n; ++i) ASSERT_TRUE(alone->ProcessFrame({(*frames_)[i], i, i * 0.2}).ok());
  for (int i = 0; i < n; ++i) {
    // b sees the frames in reverse: other images and other flows between a's calls.
    ASSERT_TRUE(b->ProcessFrame({(*frames_)[frames_->size() - 1 - i], i, i * 0.2}).ok());
    ASSERT_TRUE(a->ProcessFrame({(*frames_)[i], i, i * 0.2}).ok());
  }
  const auto ta = a->Model().trajectory, tb = alone->Model().trajectory;
  ASSERT_EQ(ta.size(), tb.size());
  for (size_t i = 0; i < ta.size(); ++i)
    EXPECT_TRUE(ta[i].world_from_frame.matrix() == tb[i].world_from_frame.matrix()) << "frame " << i;
}

TEST_F(PhantomSessionTest, BamWithCornerEpipolarPointsRegistersEveryFrame) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.epipolar_corners = 300;
  options.epipolar_grid_fraction = 0.03;
  options.epipolar_from_contours = true;  // as measured in bam.h
  const eval::EvalReport report = Run("bam", "near_light", &options);
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  ASSERT_TRUE(report.motion.available);
  EXPECT_LT(report.motion.translation_error_mm, 0.18);  // reaches 0.146
  EXPECT_LT(report.motion.rotation_error_deg, 0.065);   // reaches 0.054
  options.epipolar_corners = -1;
  EXPECT_FALSE(MakeBamReconstructor(seq_->camera, LightCalibration{}, options).ok());
}

// The epipolar fit as before the rim and the ridges were left out (BamOptions::
// epipolar_grid_max_off_axis_deg, epipolar_from_contours): still registers every frame.
TEST_F(PhantomSessionTest, BamWithContourPointsAndTheWholeGridRegistersEveryFrame) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.epipolar_from_contours = true;
  options.epipolar_grid_max_off_axis_deg = 180.0;
  const eval::EvalReport report = Run("bam", "near_light", &options);
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  ASSERT_TRUE(report.motion.available);
  EXPECT_LT(report.motion.translation_error_mm, 0.18);  // reaches 0.150
  EXPECT_LT(report.motion.rotation_error_deg, 0.075);   // reaches 0.061
  options.epipolar_grid_max_off_axis_deg = 0.0;
  EXPECT_FALSE(MakeBamReconstructor(seq_->camera, LightCalibration{}, options).ok());
}

// Grid rays only within 5 deg of the axis and no contour points: too few rays for the epipolar
// motion, so every frame falls back to the 3D-3D Omega (the option reaches the fit).
TEST_F(PhantomSessionTest, BamFallsBackTo3d3dWhenTooFewEpipolarRays) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.epipolar_grid_max_off_axis_deg = 5.0;
  options.epipolar_from_contours = false;
  auto rec = MakeBamReconstructor(seq_->camera, LightCalibration{}, options);
  ASSERT_TRUE(rec.ok()) << rec.status();
  int registered = 0;
  for (int i = 0; i < 6; ++i) {
    auto r = (*rec)->ProcessFrame({(*frames_)[i], i, seq_->frames[i].timestamp_s});
    ASSERT_TRUE(r.ok()) << r.status();
    if (i == 0 || r->status != FrameStatus::kOk) continue;
    ++registered;
    EXPECT_NE(r->message.find("3D-3D motion"), std::string::npos) << r->message;
  }
  EXPECT_EQ(registered, 5);
}

// A fast forward motion (24 mm in 30 frames, 3x the suite's speed): the flow from a reference
// left far behind loses the epipolar motion. With BamOptions::new_reference_when_tracking_lost
// the frame where it is lost becomes the next reference, and no frame falls back to the 3D-3D
// Omega after the epipolar motion has worked; without it the later frames do.
TEST(PhantomLongTest, LostEpipolarMotionStartsANewReference) {
  synth::TrajectoryOptions to;
  to.motion = "custom";
  to.num_frames = 30;
  to.translation_mm = Eigen::Vector3d(0.0, 0.0, 24.0);
  to.rotation_deg = Eigen::Vector3d(0.0, 2.0, 0.0);
  auto phantom = RenderPhantom(to, 2000);
  ASSERT_TRUE(phantom.ok()) << phantom.status();
  const Camera camera = PhantomCamera();
  const std::vector<cv::Mat>& frames = phantom->frames;
  const synth::Trajectory& traj = phantom->trajectory;
  auto run = [&](bool switch_when_lost, int* fallbacks, int* switches) {
    BamOptions options = *BamOptionsFrom(PipelineOptions{});
    options.new_reference_when_tracking_lost = switch_when_lost;
    auto rec = MakeBamReconstructor(camera, LightCalibration{}, options);
    ASSERT_TRUE(rec.ok()) << rec.status();
    bool tracked = false;
    *fallbacks = *switches = 0;
    for (int i = 0; i < to.num_frames; ++i) {
      auto r = (*rec)->ProcessFrame({frames[i], i, traj.timestamps_s[i]});
      ASSERT_TRUE(r.ok()) << r.status();
      EXPECT_TRUE(r->has_pose) << "frame " << i << ": " << r->message;
      if (r->message.find("epipolar motion") != std::string::npos && r->message.find("3D-3D") == std::string::npos) tracked = true;
      if (r->message.find("new reference") != std::string::npos) ++*switches;
      if (tracked && r->message.find("3D-3D motion (epipolar") != std::string::npos) ++*fallbacks;
    }
  };
  int fallbacks = 0, switches = 0;
  run(true, &fallbacks, &switches);
  EXPECT_EQ(fallbacks, 0);
  EXPECT_GE(switches, 1);  // reaches 2 (frames 14 and 27)
  run(false, &fallbacks, &switches);
  EXPECT_GE(fallbacks, 5);
}

// SimCol3D (another renderer, a pinhole camera; ../shared/data/real/simcol3d-10, with true
// poses): the first target's lumen start (BamOptions::epipolar_lumen_start) keeps the motion out
// of the rotation-for-translation valley its 3D-3D start led into.
TEST(SharedData, BamOnSimCol3dFollowsTheTrueRotation) {
  const std::string dir = std::string(HAUSTRA_SHARED_DATA_DIR) + "/real/simcol3d-10";
  if (!std::filesystem::exists(dir + "/camera.yaml")) GTEST_SKIP() << "shared data not found at " << dir;
  auto seq = io::ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  auto run = [&](int lumen_start) {
    BamOptions options = *BamOptionsFrom(PipelineOptions{});
    options.epipolar_lumen_start = lumen_start;
    auto rec = MakeBamReconstructor(seq->camera, LightCalibration{}, options);
    EXPECT_TRUE(rec.ok()) << rec.status();
    for (size_t i = 0; i < seq->frames.size(); ++i) {
      auto image = io::ReadFrame(*seq, static_cast<int>(i));
      EXPECT_TRUE(image.ok()) << image.status();
      auto r = (*rec)->ProcessFrame({*image, static_cast<int64_t>(i), seq->frames[i].timestamp_s});
      EXPECT_TRUE(r.ok()) << r.status();
    }
    eval::Reconstruction out;
    for (const auto& p : (*rec)->Model().trajectory) out.trajectory.push_back({p.timestamp_s, p.world_from_frame});
    auto report = eval::Evaluate(*seq, out);
    EXPECT_TRUE(report.ok()) << report.status();
    std::printf("simcol3d-10, lumen start %d: %d frames, rotation error %.3f deg, translation %.1f %%\n", lumen_start,
                report->trajectory.frames_reconstructed, report->motion.rotation_error_deg,
                report->motion.translation_error_pct.value_or(-1.0));
    return *report;
  };
  const eval::EvalReport report = run(BamOptions().epipolar_lumen_start);
  EXPECT_GE(report.trajectory.frames_reconstructed, 9);
  ASSERT_TRUE(report.motion.available);
  EXPECT_LT(report.motion.rotation_error_deg, 1.0);      // reaches 0.80 (1.02 deg true)
  ASSERT_TRUE(report.motion.translation_error_pct.has_value());
  EXPECT_LT(*report.motion.translation_error_pct, 6.0);  // reaches 4.1
  // Without the lumen start the first target's start leads astray (2.28 deg, 12.9 %).
  EXPECT_GT(run(0).motion.rotation_error_deg, 1.5);
}

TEST_F(PhantomSessionTest, SingleFrameModelIsTheReferenceFrame) {
  const eval::EvalReport report = Run("single-frame", "near_light");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 1);
  EXPECT_GE(report.folds.matched, 3);
  EXPECT_GE(report.folds.scored_depth, 2);
  EXPECT_LT(report.folds.depth_error_pct_mean, 13.0);  // reaches 11.3
}

TEST_F(PhantomSessionTest, PaperDepthModelRuns) {
  const eval::EvalReport report = Run("bam", "paper");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  EXPECT_GE(report.folds.matched, 5);
  EXPECT_LT(report.folds.depth_error_pct_mean, 30.0);          // reaches 26.4
  EXPECT_LT(report.folds.circumference_error_pct_mean, 6.0);   // reaches 4.1 (11.9 as observed)
  ASSERT_TRUE(report.motion.available);
  // The rotation is the flow's (no depth in it); the translation's length comes from the depth.
  // The 3D-3D Omega reached 0.10: over these 20 frames the paper model's depth errs by 25 %.
  EXPECT_LT(report.motion.translation_error_mm, 0.18);  // reaches 0.146 (0.41 with the length
                                                        // from the flow rays and 8-frame
                                                        // smoothing)
  EXPECT_LT(report.motion.rotation_error_deg, 0.09);   // reaches 0.074 (0.33 with the 3D-3D Omega)
}

}  // namespace
}  // namespace haustra
