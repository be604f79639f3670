// The fold-contour label registry (BAM step 6): labels carried by the flow, one to one, cheapest
// match first; new folds get new labels.
#include "core/pipeline/registry.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "tests/pipeline/shapes.h"

namespace haustra {
namespace {

using shapes::Circle;
using shapes::ConstantFlow;
using shapes::kPi;

// ---------------------------------------------------------------- Label registry

TEST(RegistryTest, FlowCarriesLabelsOneToOneAndNewFoldsGetNewLabels) {
  LabelRegistry registry;
  const Eigen::Vector2d c(160, 160);
  const auto labels0 = registry.SetReference(0, {{-1, Circle(c, 30)}, {-1, Circle(c, 60)}, {-1, Circle(c, 100)}});
  EXPECT_THAT(labels0, ::testing::ElementsAre(0, 1, 2));
  // Target: camera moved: everything shifted by (6, -4) px; the inner ring is lost; a new fold
  // appears at radius 15. Contours are given in a different order.
  const Eigen::Vector2d c1 = c + Eigen::Vector2d(6, -4);
  const cv::Mat flow = ConstantFlow({320, 320}, 6, -4);
  const auto labels1 = registry.Assign(1, {Circle(c1, 100), Circle(c1, 15), Circle(c1, 60)}, flow, 320);
  EXPECT_THAT(labels1, ::testing::ElementsAre(2, 3, 1));
  // Without the flow, the shift (7 px) exceeds the 4 px threshold for the reference, but the
  // previous-frame match keeps the new fold's label 3 when it moves a little.
  const Eigen::Vector2d c2 = c1 + Eigen::Vector2d(1, 1);
  const auto labels2 = registry.Assign(2, {Circle(c2, 15.5)}, ConstantFlow({320, 320}, 7, -3), 320);
  EXPECT_THAT(labels2, ::testing::ElementsAre(3));
}

TEST(RegistryTest, PartialContourMatchesItsRing) {
  LabelRegistry registry;
  const Eigen::Vector2d c(160, 160);
  registry.SetReference(0, {{-1, Circle(c, 50)}, {-1, Circle(c, 80)}});
  // Half of the outer ring, slightly displaced (within tolerance), matches label 1.
  const auto labels = registry.Assign(1, {Circle(c + Eigen::Vector2d(2, 0), 80, 2.0, 0.2, kPi)}, cv::Mat(), 320);
  EXPECT_THAT(labels, ::testing::ElementsAre(1));
}

TEST(RegistryTest, TooFarIsNotAMatch) {
  LabelRegistry registry;
  const Eigen::Vector2d c(160, 160);
  registry.SetReference(0, {{-1, Circle(c, 50)}});
  // 12 px off with a zero flow: no match (threshold 4 px at 320 px), new label.
  const auto labels = registry.Assign(1, {Circle(c, 62)}, ConstantFlow({320, 320}, 0, 0), 320);
  EXPECT_THAT(labels, ::testing::ElementsAre(1));
}

// Two target contours both within the overlap window of one reference contour (1 px and 3 px
// off, each a match on its own: threshold 4 px at 320 px, window 2.5 x that): the cheaper match
// takes the reference's label, in either order of the targets; the other gets a new label.
TEST(RegistryTest, TheCheapestOfTwoCandidateContoursTakesTheLabel) {
  const Eigen::Vector2d c(160, 160);
  const double reference_radius_px = 50.0;
  const auto near = Circle(c, reference_radius_px + 1.0);
  const auto far = Circle(c, reference_radius_px + 3.0);
  const cv::Mat flow = ConstantFlow({320, 320}, 0, 0);
  for (const auto& alone : {near, far}) {
    LabelRegistry registry;
    registry.SetReference(0, {{-1, Circle(c, reference_radius_px)}});
    EXPECT_THAT(registry.Assign(1, {alone}, flow, 320), ::testing::ElementsAre(0));
  }
  {
    LabelRegistry registry;
    registry.SetReference(0, {{-1, Circle(c, reference_radius_px)}});
    EXPECT_THAT(registry.Assign(1, {far, near}, flow, 320), ::testing::ElementsAre(1, 0));
  }
  {
    LabelRegistry registry;
    registry.SetReference(0, {{-1, Circle(c, reference_radius_px)}});
    EXPECT_THAT(registry.Assign(1, {near, far}, flow, 320), ::testing::ElementsAre(0, 1));
  }
}

// The distance and nearest vertex of DistanceToPolyline (and of DistanceToPolylineWithin, within
// its bound) equal those of testing every segment in order (the first segment at the smallest
// distance wins), on rings, arcs with uneven spacing,
// repeated vertices and points near, on and far from the line.
TEST(RegistryTest, DistanceToPolylineEqualsTheSegmentBySegmentMinimum) {
  auto brute = [](const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line, int* vertex) {
    double best = std::numeric_limits<double>::infinity();
    *vertex = -1;
    if (line.size() == 1) {
      best = (p - line[0]).norm();
      *vertex = 0;
    }
    for (size_t i = 0; i + 1 < line.size(); ++i) {
      const Eigen::Vector2d ab = line[i + 1] - line[i];
      const double len2 = ab.squaredNorm();
      const double t = len2 > 0 ? std::clamp((p - line[i]).dot(ab) / len2, 0.0, 1.0) : 0.0;
      const double d = (line[i] + t * ab - p).norm();
      if (d < best) {
        best = d;
        *vertex = static_cast<int>(t < 0.5 ? i : i + 1);
      }
    }
    return best;
  };
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    const int n = 1 + static_cast<int>(unit(rng) * 300);
    const Eigen::Vector2d centre(160 + 40 * unit(rng), 160 + 40 * unit(rng));
    const double radius = 5 + 100 * unit(rng), arc = 2 * M_PI * (0.2 + unit(rng));
    std::vector<Eigen::Vector2d> line;
    for (int i = 0; i < n; ++i) {
      const double a = arc * std::pow(static_cast<double>(i) / n, 0.5 + unit(rng));
      line.emplace_back(centre + radius * Eigen::Vector2d(std::cos(a), std::sin(a)));
      if (unit(rng) < 0.05) line.push_back(line.back());  // a repeated vertex
    }
    for (int k = 0; k < 50; ++k) {
      Eigen::Vector2d p(320 * unit(rng), 320 * unit(rng));
      if (k % 3 == 0) p = line[static_cast<size_t>(unit(rng) * line.size()) % line.size()];
      if (k % 3 == 1) p += Eigen::Vector2d(unit(rng) - 0.5, unit(rng) - 0.5);
      int expected_vertex = -2, vertex = -3;
      const double expected = brute(p, line, &expected_vertex);
      ASSERT_EQ(DistanceToPolyline(p, line, &vertex), expected) << "trial " << trial << " point " << k;
      ASSERT_EQ(vertex, expected_vertex) << "trial " << trial << " point " << k;
      // Within a bound: the same distance and vertex where it is within the bound, and some
      // value above the bound elsewhere (bounds below, at and above the distance).
      const double longest = LongestSegment(line);
      for (const double bound : {0.5 * expected, expected, 2.0 * expected + 0.1, 3.0}) {
        int bounded_vertex = -3;
        const double d = DistanceToPolylineWithin(p, line, longest, bound, &bounded_vertex);
        if (expected <= bound) {
          ASSERT_EQ(d, expected) << "trial " << trial << " point " << k << " bound " << bound;
          ASSERT_EQ(bounded_vertex, expected_vertex) << "trial " << trial << " point " << k;
        } else {
          ASSERT_GT(d, bound) << "trial " << trial << " point " << k << " bound " << bound;
        }
      }
    }
  }
}

}  // namespace
}  // namespace haustra
