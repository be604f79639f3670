// The 3D-3D registration (Xu et al., Eq. 10-12): the rigid motion of corresponding contour
// points, the flow's point correspondences, the best Omega.
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/common/geometry.h"
#include "core/pipeline/registration.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<Eigen::Vector2d> Circle(const Eigen::Vector2d& c, double r, double spacing_px = 2.0) {
  std::vector<Eigen::Vector2d> pts;
  const int n = std::max(8, static_cast<int>(2 * kPi * r / spacing_px));
  for (int i = 0; i < n; ++i) {
    const double a = 2 * kPi * i / n;
    pts.emplace_back(c.x() + r * std::cos(a), c.y() + r * std::sin(a));
  }
  return pts;
}

cv::Mat ConstantFlow(cv::Size size, double dx, double dy) {
  return cv::Mat(size, CV_32FC2, cv::Scalar(dx, dy));
}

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
                      CorrespondenceOptions{.max_distance_px = 2.0}, &q, &p);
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

}  // namespace
}  // namespace haustra
