// The travel meter: path length robust to tremor, and the distance from the start along the
// way in, which a return leg brings back down.
#include <algorithm>
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/common/travel.h"

namespace haustra {
namespace {

const Eigen::Vector3d kAhead = Eigen::Vector3d::UnitZ();

TEST(TravelMeter, PassForwardAndBackWithTheCameraLookingAhead) {
  TravelMeter meter(1.0);
  for (int i = 0; i <= 60; ++i) meter.Add(Eigen::Vector3d(0.0, 0.0, 1.0 * i), kAhead);  // 60 mm in
  EXPECT_NEAR(meter.travel(), 60.0, 1e-9);
  EXPECT_NEAR(meter.distance_from_start(), 60.0, 1e-9);
  // 40 mm back, drifting 4 mm aside: the travel takes the whole path, the distance in the
  // component along the view.
  for (int i = 1; i <= 40; ++i) meter.Add(Eigen::Vector3d(0.1 * i, 0.0, 60.0 - i), kAhead);
  EXPECT_NEAR(meter.travel(), 60.0 + 40.0 * std::sqrt(1.01), 1e-9);
  EXPECT_NEAR(meter.distance_from_start(), 20.0, 1e-9);
  // Along a bend the view turns with the path: the distance in follows the arc.
  TravelMeter bend(0.5);
  for (int i = 0; i <= 90; ++i) {
    const double a = i * M_PI / 180.0;  // a quarter circle of radius 50 mm
    bend.Add(Eigen::Vector3d(50.0 * (1.0 - std::cos(a)), 0.0, 50.0 * std::sin(a)),
             Eigen::Vector3d(std::sin(a), 0.0, std::cos(a)));
  }
  EXPECT_NEAR(bend.travel(), 25.0 * M_PI, 0.01);
  EXPECT_NEAR(bend.distance_from_start(), 25.0 * M_PI, 0.05);
}

TEST(TravelMeter, TremorBelowTheStepDoesNotAccumulate) {
  TravelMeter meter(1.0);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  Eigen::Vector3d first = Eigen::Vector3d::Zero(), latest = Eigen::Vector3d::Zero();
  double farthest = 0.0;
  for (int i = 0; i < 1000; ++i) {
    latest = Eigen::Vector3d(jitter(rng), jitter(rng), jitter(rng));
    if (i == 0) first = latest;
    meter.Add(latest, kAhead);
    // Nothing is counted: the reading is the step under way, the farthest the tremor has gone
    // from the first position, and stays under a step however long it goes on.
    farthest = std::max(farthest, (latest - first).norm());
    ASSERT_NEAR(meter.travel(), farthest, 1e-12) << "after " << i + 1 << " positions";
    ASSERT_LT(meter.travel(), 1.0);
  }
  EXPECT_NEAR(meter.distance_from_start(), (latest - first).z(), 1e-12);
  // The same tremor on a 20 mm pass forward: the path is still about 20 mm (each counted step
  // is at least 1 mm; the jitter adds at most its amplitude per step).
  TravelMeter pass(1.0);
  for (int i = 0; i <= 200; ++i) {
    pass.Add(Eigen::Vector3d(jitter(rng), jitter(rng), 0.1 * i + jitter(rng)), kAhead);
  }
  EXPECT_GT(pass.travel(), 19.0);
  EXPECT_LT(pass.travel(), 24.0);
  EXPECT_NEAR(pass.distance_from_start(), 20.0, 1.0);
}

// The step under way counts as far as it has come, so the reading does not lag the capsule.
TEST(TravelMeter, TheStepUnderWayCounts) {
  TravelMeter meter(1.0);
  meter.Add(Eigen::Vector3d::Zero(), kAhead);
  meter.Add(Eigen::Vector3d(0.0, 0.0, 0.4), kAhead);
  EXPECT_NEAR(meter.travel(), 0.4, 1e-12);
  EXPECT_NEAR(meter.distance_from_start(), 0.4, 1e-12);
  meter.Add(Eigen::Vector3d(0.0, 0.0, 0.8), kAhead);
  EXPECT_NEAR(meter.travel(), 0.8, 1e-12);
  meter.Add(Eigen::Vector3d(0.0, 0.0, 1.2), kAhead);  // counted: the next step starts here
  EXPECT_NEAR(meter.travel(), 1.2, 1e-12);
  meter.Add(Eigen::Vector3d(0.0, 0.0, 1.0), kAhead);  // 0.2 back, under way
  EXPECT_NEAR(meter.travel(), 1.4, 1e-12);
  EXPECT_NEAR(meter.distance_from_start(), 1.0, 1e-12);
  meter.Add(Eigen::Vector3d(0.0, 0.0, 1.1), kAhead);  // nearer the counted position again:
  EXPECT_NEAR(meter.travel(), 1.4, 1e-12);             // the reading does not fall
  EXPECT_NEAR(meter.distance_from_start(), 1.1, 1e-12);
}

TEST(TravelMeter, NonFinitePositionsAreIgnored) {
  TravelMeter meter(1.0);
  meter.Add(Eigen::Vector3d(std::nan(""), 0.0, 0.0), kAhead);
  meter.Add(Eigen::Vector3d::Zero(), kAhead);
  meter.Add(Eigen::Vector3d(std::nan(""), 0.0, 0.0), kAhead);
  meter.Add(Eigen::Vector3d(0.0, 0.0, 3.0), kAhead);
  EXPECT_NEAR(meter.travel(), 3.0, 1e-12);
  EXPECT_NEAR(meter.distance_from_start(), 3.0, 1e-12);
}

}  // namespace
}  // namespace haustra
