#include "core/common/geometry.h"

#include <cmath>

#include <gtest/gtest.h>

namespace haustra {
namespace {

TEST(Geometry, RotationVectorRoundTrip) {
  const Eigen::Vector3d rv(0.1, -0.2, 0.3);
  const Eigen::Isometry3d t = MakeIsometry(rv, Eigen::Vector3d(1, 2, 3));
  EXPECT_TRUE(RotationVector(t.linear()).isApprox(rv, 1e-12));
  EXPECT_NEAR(RotationAngleDeg(t.linear()), rv.norm() * 180.0 / M_PI, 1e-9);
  EXPECT_TRUE(t.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
}

TEST(Geometry, RotationBetweenRaysRecoversTheRotation) {
  const Eigen::Matrix3d truth = MakeIsometry(Eigen::Vector3d(0.02, -0.05, 0.3), Eigen::Vector3d::Zero()).linear();
  Points3d a, b;
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector3d ray = Eigen::Vector3d(std::sin(i * 0.7), std::cos(i * 1.3), 2.0 + std::sin(i * 0.3)).normalized();
    b.push_back(ray * (1.0 + i));  // lengths do not matter
    a.push_back(truth * ray);
  }
  EXPECT_LT(RotationAngleDeg(RotationBetweenRays(a, b).transpose() * truth), 1e-9);
  // A proper rotation even when the directions are mirrored (the best reflection excluded).
  Points3d mirrored = b;
  for (auto& p : mirrored) p.x() = -p.x();
  EXPECT_NEAR(RotationBetweenRays(a, mirrored).determinant(), 1.0, 1e-9);
  EXPECT_TRUE(RotationBetweenRays({a[0]}, {b[0]}).isIdentity());
}

TEST(Geometry, CircleLengthAndCentroid) {
  // A regular 1000-gon of radius 10 centred at (1, 2, 3): length -> 2 pi r.
  Points3d ring;
  for (int i = 0; i < 1000; ++i) {
    const double a = 2 * M_PI * i / 1000;
    ring.emplace_back(1 + 10 * std::cos(a), 2 + 10 * std::sin(a), 3);
  }
  EXPECT_NEAR(PolylineLength(ring, true), 2 * M_PI * 10, 1e-3);
  EXPECT_NEAR(PolylineLength(ring, false), 2 * M_PI * 10 * 999 / 1000, 1e-3);
  EXPECT_TRUE(ArcLengthCentroid(ring, true).isApprox(Eigen::Vector3d(1, 2, 3), 1e-6));
}

TEST(Geometry, ArcLengthCentroidIgnoresSamplingDensity) {
  // A square with many points crowded on one side: the vertex mean is biased, the arc-length
  // centroid is not.
  Points3d sq;
  for (int i = 0; i < 100; ++i) sq.emplace_back(i / 100.0, 0, 0);
  sq.emplace_back(1, 0, 0);
  sq.emplace_back(1, 1, 0);
  sq.emplace_back(0, 1, 0);
  const Eigen::Vector3d c = ArcLengthCentroid(sq, true, 4000);
  EXPECT_NEAR(c.x(), 0.5, 1e-3);
  EXPECT_NEAR(c.y(), 0.5, 1e-3);
}

TEST(Geometry, ResampleOpenKeepsEnds) {
  const Points3d line{{0, 0, 0}, {10, 0, 0}};
  const Points3d r = ResamplePolyline(line, 11, false);
  ASSERT_EQ(r.size(), 11u);
  EXPECT_NEAR(r.front().x(), 0, 1e-12);
  EXPECT_NEAR(r.back().x(), 10, 1e-12);
  EXPECT_NEAR(r[3].x(), 3, 1e-12);
}

}  // namespace
}  // namespace haustra
