// Ring fusion (Eq. 13 read as fusion): per-azimuth medians of a fold's observations, planar
// rings, the model's shape tests and the doubled-ring test.
#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/pipeline/fusion.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;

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
  // Settled rings (the first two here) are not tested against each other, only against the rest.
  const auto settled = DropDoubledRings({RingFold(7, 60, 17, true), RingFold(8, 61, 17, true),
                                         RingFold(9, 60.5, 17, false), RingFold(10, 85, 17, true)},
                                        {0.05, 0.05, 0.02, 0.05}, 0.4, 2);
  ASSERT_EQ(settled.size(), 3u);
  EXPECT_EQ(settled[0].label, 7);
  EXPECT_EQ(settled[1].label, 8);
  EXPECT_EQ(settled[2].label, 10);  // the open ring 9 doubles 7 and 8
}

// The fusion takes, per azimuth bin, the median over the observations: a few observations with
// a gross depth error (a specular frame, a wrong light) leave the ring where the others see it,
// which a mean would not (3 of 12 observations 50 % too deep: a mean would put the ring at
// 90 mm, 12 % too wide).
TEST(FuseFoldTest, TheMedianOverObservationsIgnoresOutlierObservations) {
  std::vector<FoldObservation> observations;
  for (int k = 0; k < 12; ++k) {
    FoldObservation o;
    o.frame_index = k;
    o.closed = true;
    const double depth_factor = k % 4 == 3 ? 1.5 : 1.0;  // frames 3, 7 and 11 err
    for (int i = 0; i < 180; ++i) {
      const double az = 2 * kPi * i / 180;
      o.points_world_mm.push_back(depth_factor * Eigen::Vector3d(20.0 * std::cos(az), 20.0 * std::sin(az), 80.0));
    }
    observations.push_back(std::move(o));
  }
  for (const bool planar : {true, false}) {
    FusionOptions options;
    options.planar_rings = planar;
    const RegisteredFold fold = FuseFold(1, observations, options);
    ASSERT_TRUE(fold.closed);
    ASSERT_FALSE(fold.points_world_mm.empty());
    for (const auto& p : fold.points_world_mm) EXPECT_NEAR(p.z(), 80.0, 0.5) << "planar " << planar;
    EXPECT_NEAR(fold.circumference_mm, 2 * kPi * 20.0, 0.01 * 2 * kPi * 20.0) << "planar " << planar;
  }
}

// The model keeps a ring whose observations agree and that runs around the lumen, and drops an
// edge whose observations scatter (it moves with the light) and a ring seen too rarely.
TEST(FuseModelRingsTest, KeepsAgreeingRingsSeenOftenEnough) {
  std::map<int, std::vector<FoldObservation>> observations;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> shift(-8.0, 8.0);
  for (int k = 0; k < 10; ++k) {
    FoldObservation fold, edge;
    fold.frame_index = edge.frame_index = k;
    fold.closed = edge.closed = true;
    const Eigen::Vector3d offset(shift(rng), shift(rng), shift(rng));  // the edge's drift
    for (int i = 0; i < 180; ++i) {
      const double az = 2 * kPi * i / 180;
      const Eigen::Vector3d p(20.0 * std::cos(az), 20.0 * std::sin(az), 80.0);
      fold.points_world_mm.push_back(p);
      edge.points_world_mm.push_back(p + Eigen::Vector3d(0.0, 0.0, 40.0) + offset);
    }
    observations[0].push_back(fold);
    observations[1].push_back(edge);
    if (k < 2) observations[2].push_back(fold);  // seen in 2 of 10 frames
  }
  for (auto& o : observations[2])
    for (auto& p : o.points_world_mm) p.z() += 60.0;  // a third ring, far from the others
  const std::vector<RegisteredFold> rings = FuseModelRings(observations, 10, FusionOptions{});
  ASSERT_EQ(rings.size(), 1u);
  EXPECT_EQ(rings[0].label, 0);
  EXPECT_EQ(rings[0].observations, 10);
  // With fewer registered frames the rare ring is seen often enough (min_observations = 2).
  FusionOptions lenient;
  lenient.min_observations = 2;
  EXPECT_EQ(FuseModelRings(observations, 10, lenient).size(), 2u);
}

// The model accumulates: a ring seen in 10 frames of a 2,000-frame session stays in it (10 of
// the 50-frame window: FusionOptions::observation_window_frames), a ring seen in 2 frames is
// dropped.
TEST(FuseModelRingsTest, AFoldPassedLongAgoStaysInTheModel) {
  std::map<int, std::vector<FoldObservation>> observations;
  const auto ring = [](int64_t frame, double z_mm) {
    FoldObservation o;
    o.frame_index = frame;
    o.closed = true;
    for (int i = 0; i < 180; ++i) {
      const double az = 2 * kPi * i / 180;
      o.points_world_mm.push_back(Eigen::Vector3d(20.0 * std::cos(az), 20.0 * std::sin(az), z_mm));
    }
    return o;
  };
  for (int k = 0; k < 10; ++k) observations[0].push_back(ring(k, 80.0));
  observations[1] = {ring(3, 160.0), ring(6, 160.0)};
  const std::vector<RegisteredFold> rings = FuseModelRings(observations, 2000, FusionOptions{});
  ASSERT_EQ(rings.size(), 1u);
  EXPECT_EQ(rings[0].label, 0);
  EXPECT_EQ(rings[0].observations, 10);
}

// A closed ring of radius 20 mm at z_mm, as frame `frame` sees it, points shifted by noise_mm.
FoldObservation RingAt(int64_t frame, double z_mm, double noise_mm = 0.0, uint32_t seed = 0) {
  std::mt19937 rng(seed + static_cast<uint32_t>(frame));
  std::normal_distribution<double> noise(0.0, noise_mm > 0.0 ? noise_mm : 1e-12);
  FoldObservation o;
  o.frame_index = frame;
  o.closed = true;
  o.camera_centre_world = Eigen::Vector3d(0.0, 0.0, z_mm - 60.0);
  for (int i = 0; i < 180; ++i) {
    const double az = 2 * kPi * i / 180;
    o.points_world_mm.push_back(Eigen::Vector3d(20.0 * std::cos(az) + noise(rng),
                                                20.0 * std::sin(az) + noise(rng), z_mm + noise(rng)));
  }
  return o;
}

// A fold seen in every one of 10,000 frames is one ring fused from at most
// max_kept_observations of them, with the counts of all.
TEST(FoldMapTest, AFoldSeenForTenThousandFramesIsOneBoundedRing) {
  FusionOptions options;
  FoldMap map(options);
  for (int64_t k = 0; k < 10000; ++k) {
    map.Add(7, RingAt(k, 80.0, 0.3, 1));
    map.EndFrame(static_cast<size_t>(k + 1));
    ASSERT_LE(map.kept_observations(), static_cast<size_t>(options.max_kept_observations));
  }
  const std::vector<RegisteredFold> rings = map.Rings(10000);
  ASSERT_EQ(rings.size(), 1u);
  EXPECT_EQ(rings[0].label, 7);
  EXPECT_EQ(rings[0].observations, 10000);
  EXPECT_EQ(rings[0].first_frame, 0);
  EXPECT_EQ(rings[0].last_frame, 9999);
  EXPECT_TRUE(rings[0].closed);
  EXPECT_NEAR(rings[0].circumference_mm, 2 * kPi * 20.0, 0.02 * 2 * kPi * 20.0);
  // Observations that agree, and many: near 1.
  EXPECT_GT(rings[0].confidence, 0.8);
  EXPECT_LE(rings[0].confidence, 1.0);
}

// The views as a fold is lost come last (far, small, a px from the next fold's ring, where the
// flow can carry its label onto that fold): its kept sample spreads over its whole life, so its
// last 40 of 340 views, on a fold 20 mm further on, do not move its ring there.
TEST(FoldMapTest, AFoldsLastViewsDoNotOutvoteItsLife) {
  FusionOptions options;
  FoldMap map(options);
  size_t registered = 0;
  for (int64_t k = 0; k < 400; ++k) {
    if (k < 340) map.Add(7, RingAt(k, k < 300 ? 80.0 : 100.0, 0.3, 1));
    map.EndFrame(++registered);
  }
  ASSERT_EQ(map.live_labels(), 0u);  // retired
  const std::vector<RegisteredFold> rings = map.Rings(registered);
  ASSERT_EQ(rings.size(), 1u);
  EXPECT_EQ(rings[0].observations, 340);
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& p : rings[0].points_world_mm) centroid += p;
  centroid /= static_cast<double>(rings[0].points_world_mm.size());
  EXPECT_NEAR(centroid.z(), 80.0, 2.0);
}

// A fold lost and found again a few frames later under a new label, while the trajectory
// drifted over its life: label A's views move from z = 80 to 100 mm over 200 frames, so its
// ring (the sample of its whole life) lies near 90 mm, 10 mm (half a radius) from label B,
// which begins 6 frames after A is lost, where A was lost. B is A's fold found again: one
// ring. Label C, beginning with B 20 mm further on, is the next fold: a ring of its own.
TEST(FoldMapTest, AFoldLostAndFoundAgainSoonAfterIsOneRing) {
  FoldMap map(FusionOptions{});
  size_t registered = 0;
  for (int64_t k = 0; k < 300; ++k) {
    if (k < 200) map.Add(0, RingAt(k, 80.0 + 20.0 * static_cast<double>(k) / 199.0, 0.3, 1));
    if (k >= 206 && k < 218) {
      map.Add(1, RingAt(k, 100.0, 0.3, 2));
      map.Add(2, RingAt(k, 120.0, 0.3, 3));
    }
    map.EndFrame(++registered);
  }
  ASSERT_EQ(map.live_labels(), 0u);
  const std::vector<RegisteredFold> rings = map.Rings(registered);
  ASSERT_EQ(rings.size(), 2u);
  EXPECT_EQ(rings[0].label, 0);
  EXPECT_EQ(rings[0].observations, 200 + 12);
  EXPECT_EQ(rings[0].first_frame, 0);
  EXPECT_EQ(rings[0].last_frame, 217);
  EXPECT_EQ(rings[1].label, 2);
  EXPECT_EQ(rings[1].observations, 12);
}

// The same after a revisit: fold A (label 0, z = 80 mm) is seen again by label 1, whose views
// drift to z = 95 mm before it is lost; label 2 begins 6 frames later at 95.5 mm. The revisit's
// ring keeps label 1's last views, so label 2 is the fold found again: one ring of all three.
TEST(FoldMapTest, AFoldLostSoonAfterARevisitIsFoundAgainWhereTheRevisitLostIt) {
  FoldMap map(FusionOptions{});
  size_t registered = 0;
  for (int64_t k = 0; k < 400; ++k) {
    if (k < 100) map.Add(0, RingAt(k, 80.0, 0.3, 1));
    if (k >= 200 && k < 300) map.Add(1, RingAt(k, 80.0 + 15.0 * static_cast<double>(k - 200) / 99.0, 0.3, 2));
    if (k >= 306 && k < 318) map.Add(2, RingAt(k, 95.5, 0.3, 3));
    map.EndFrame(++registered);
  }
  ASSERT_EQ(map.live_labels(), 0u);
  const std::vector<RegisteredFold> rings = map.Rings(registered);
  ASSERT_EQ(rings.size(), 1u);
  EXPECT_EQ(rings[0].label, 0);
  EXPECT_EQ(rings[0].observations, 100 + 100 + 12);
  EXPECT_EQ(rings[0].first_frame, 0);
  EXPECT_EQ(rings[0].last_frame, 317);
}

TEST(RingConfidenceTest, AgreementTimesASaturatingCount) {
  const FusionOptions options;  // max_fusion_residual 0.15
  EXPECT_DOUBLE_EQ(RingConfidence(0.0, 10, options), 1.0 - std::exp(-1.0));
  EXPECT_NEAR(RingConfidence(0.075, 50, options), 0.5 * (1.0 - std::exp(-5.0)), 1e-12);
  EXPECT_EQ(RingConfidence(0.2, 50, options), 0.0);  // beyond what the model keeps
  EXPECT_EQ(RingConfidence(0.0, 0, options), 0.0);
}

// While nothing is thinned or retired, the map's rings are FuseModelRings' on every observation.
TEST(FoldMapTest, ShortSessionsGiveFuseModelRingsRings) {
  FoldMap map(FusionOptions{});
  std::map<int, std::vector<FoldObservation>> all;
  for (int64_t k = 0; k < 30; ++k) {
    for (int label : {0, 1}) {
      FoldObservation o = RingAt(k, label == 0 ? 80.0 : 130.0, 0.5, 10 * label);
      all[label].push_back(o);
      map.Add(label, std::move(o));
    }
    map.EndFrame(static_cast<size_t>(k + 1));
  }
  const std::vector<RegisteredFold> expected = FuseModelRings(all, 30, FusionOptions{});
  const std::vector<RegisteredFold> rings = map.Rings(30);
  ASSERT_EQ(rings.size(), expected.size());
  ASSERT_EQ(rings.size(), 2u);
  for (size_t i = 0; i < rings.size(); ++i) {
    EXPECT_EQ(rings[i].label, expected[i].label);
    EXPECT_EQ(rings[i].observations, expected[i].observations);
    ASSERT_EQ(rings[i].points_world_mm.size(), expected[i].points_world_mm.size());
    for (size_t j = 0; j < rings[i].points_world_mm.size(); ++j) {
      EXPECT_LT((rings[i].points_world_mm[j] - expected[i].points_world_mm[j]).norm(), 1e-9);
    }
  }
}

// Rings() keeps each live label's fusion until the label is observed again: asked after every
// frame, with label 0 in view throughout and label 1 out of view after frame 10 (live, not yet
// retired), it gives what a map asked only at the end gives, and label 0's ring follows its
// newest observations (its fold moves from 80 to 90 mm at frame 20).
TEST(FoldMapTest, RingsAskedEveryFrameEqualRingsAskedOnce) {
  FoldMap asked(FusionOptions{}), once(FusionOptions{});
  std::vector<RegisteredFold> before_move;
  for (int64_t k = 0; k < 40; ++k) {
    std::vector<std::pair<int, FoldObservation>> seen = {{0, RingAt(k, k < 20 ? 80.0 : 90.0, 0.3, 1)}};
    if (k <= 10) seen.push_back({1, RingAt(k, 130.0, 0.3, 2)});
    for (auto& [label, o] : seen) {
      asked.Add(label, o);
      once.Add(label, std::move(o));
    }
    asked.EndFrame(static_cast<size_t>(k + 1));
    once.EndFrame(static_cast<size_t>(k + 1));
    const std::vector<RegisteredFold> rings = asked.Rings(static_cast<size_t>(k + 1));
    if (k == 19) before_move = rings;
  }
  const std::vector<RegisteredFold> a = asked.Rings(40), b = once.Rings(40);
  ASSERT_EQ(a.size(), 2u);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].label, b[i].label);
    EXPECT_EQ(a[i].observations, b[i].observations);
    EXPECT_EQ(a[i].last_frame, b[i].last_frame);
    EXPECT_EQ(a[i].confidence, b[i].confidence);
    EXPECT_EQ(a[i].points_world_mm, b[i].points_world_mm);
  }
  ASSERT_FALSE(before_move.empty());
  EXPECT_EQ(before_move[0].label, 0);
  EXPECT_NE(before_move[0].points_world_mm, a[0].points_world_mm);
  EXPECT_EQ(a[0].last_frame, 39);
}

// A pass forward and back: fold A (label 0) is passed, retired, and seen again on the way back
// under a new label (5): one ring, the first label, the counts of both passes; fold B, elsewhere,
// stays a ring of its own; a label seen too rarely is freed without a ring.
TEST(FoldMapTest, AFoldSeenAgainUnderANewLabelIsMergedByGeometry) {
  FusionOptions options;
  options.retire_after_frames = 20;
  FoldMap map(options);
  size_t registered = 0;
  auto frame = [&](int64_t k, const std::vector<std::pair<int, double>>& seen) {
    for (const auto& [label, z] : seen) map.Add(label, RingAt(k, z, 0.4, label));
    map.EndFrame(++registered);
  };
  for (int64_t k = 0; k < 40; ++k) frame(k, {{0, 80.0}, {1, 140.0}});
  frame(40, {{2, 300.0}});                                  // once: never a ring
  for (int64_t k = 41; k < 100; ++k) frame(k, {{1, 140.0}});  // A retires, B stays live
  EXPECT_EQ(map.retired_rings(), 1u);
  for (int64_t k = 100; k < 130; ++k) frame(k, {{5, 80.5}});  // A again, B retires
  for (int64_t k = 130; k < 160; ++k) frame(k, {});           // everything retires
  EXPECT_EQ(map.live_labels(), 0u);
  EXPECT_EQ(map.retired_rings(), 2u);
  const std::vector<RegisteredFold> rings = map.Rings(registered);
  ASSERT_EQ(rings.size(), 2u);
  EXPECT_EQ(rings[0].label, 0);
  EXPECT_EQ(rings[0].observations, 40 + 30);
  EXPECT_EQ(rings[0].first_frame, 0);
  EXPECT_EQ(rings[0].last_frame, 129);
  EXPECT_EQ(rings[1].label, 1);
  EXPECT_EQ(rings[1].observations, 40 + 59);  // not in frame 40
  for (const RegisteredFold& ring : rings) {
    EXPECT_GT(ring.confidence, 0.5) << ring.label;  // agreeing observations, 70 and 99 of them
    EXPECT_LE(ring.confidence, 1.0) << ring.label;
  }
}

// A pass forward through five folds 60 mm apart and back through them, the trajectory drifting
// on the way back: each fold seen again lies a further (3, 0, -2.5) mm off where it was first
// seen (4.5 mm more per fold, 19.5 mm for the last: beyond the doubled-ring distance of 8 mm
// on its own). Each fold is found again under its new label with the drift of the fold found
// before it: one ring per fold, the first pass's label and first frame, the counts of both
// passes. A fold never seen on the way forward (30 mm from its neighbours) stays a ring of its
// own. With the revisit test never run, the drifted folds double.
TEST(FoldMapTest, AFoldSeenAgainAfterTheTrajectoryDriftedIsFoundAgain) {
  auto run = [](FoldMap* map) {
    size_t registered = 0;
    auto frame = [&](int64_t k, int label, Eigen::Vector3d drift_mm, double z_mm) {
      FoldObservation o = RingAt(k, z_mm, 0.3, static_cast<uint32_t>(label));
      for (Eigen::Vector3d& p : o.points_world_mm) p += drift_mm;
      o.camera_centre_world += drift_mm;
      map->Add(label, std::move(o));
      map->EndFrame(++registered);
    };
    int64_t k = 0;
    for (int fold = 0; fold < 5; ++fold) {
      for (int i = 0; i < 30; ++i, ++k) frame(k, fold, Eigen::Vector3d::Zero(), 80.0 + 60.0 * fold);
    }
    for (int i = 0; i < 30; ++i) map->EndFrame(++registered), ++k;  // the turn: all retire
    const Eigen::Vector3d step_mm(3.0, 0.0, -2.5);
    for (int fold = 4; fold >= 0; --fold) {
      const Eigen::Vector3d drift_mm = static_cast<double>(5 - fold) * step_mm;
      for (int i = 0; i < 30; ++i, ++k) frame(k, 10 + fold, drift_mm, 80.0 + 60.0 * fold);
      if (fold == 3) {
        for (int i = 0; i < 30; ++i, ++k) frame(k, 20, drift_mm + step_mm / 2, 80.0 + 60.0 * 2 + 30.0);
      }
    }
    return registered;
  };
  FusionOptions options;
  options.retire_after_frames = 20;
  ASSERT_LT(options.max_duplicate_distance_fraction * 20.0, 19.5);
  FoldMap map(options);
  const size_t registered = run(&map);
  const std::vector<RegisteredFold> rings = map.Rings(registered);
  ASSERT_EQ(rings.size(), 6u);
  for (int fold = 0; fold < 5; ++fold) {
    const RegisteredFold& ring = rings[fold];
    EXPECT_EQ(ring.label, fold);
    EXPECT_EQ(ring.first_frame, 30 * fold);
    EXPECT_EQ(ring.observations, 60) << "fold " << fold;
    EXPECT_GT(ring.last_frame, 180) << "fold " << fold;  // seen again on the way back
    // Where the first pass saw it.
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& p : ring.points_world_mm) centre += p;
    centre /= static_cast<double>(ring.points_world_mm.size());
    EXPECT_LT((centre - Eigen::Vector3d(0, 0, 80.0 + 60.0 * fold)).norm(), 1.0) << "fold " << fold;
  }
  EXPECT_EQ(rings[5].label, 20);
  EXPECT_EQ(rings[5].observations, 30);
  EXPECT_EQ(map.revisits(), 1u);  // fold 0's second label, live, reports into its ring
  EXPECT_LT((map.revisit_offset_mm() + 5.0 * Eigen::Vector3d(3.0, 0.0, -2.5)).norm(), 1.0);

  FusionOptions never = options;
  never.revisit_check_observations = 1 << 30;
  FoldMap without(never);
  EXPECT_GT(without.Rings(run(&without)).size(), 6u);
}

// A label's first observations can double the wrong retired ring: here its first 24 lie 4 mm
// from fold A (z = 80 mm) and 8 mm from fold B (z = 92 mm), the next 60 on B. The label is
// tested again as its ring grows, and reports into B, the fold it is; A keeps its own counts.
TEST(FoldMapTest, ARevisitIsDecidedAgainAsTheLabelsRingGrows) {
  auto run = [](FusionOptions options) {
    options.retire_after_frames = 5;
    FoldMap map(options);
    size_t registered = 0;
    int64_t k = 0;
    for (; k < 30; ++k) map.Add(0, RingAt(k, 80.0, 0.3, 1)), map.EndFrame(++registered);
    for (; k < 60; ++k) map.Add(1, RingAt(k, 92.0, 0.3, 2)), map.EndFrame(++registered);
    for (; k < 70; ++k) map.EndFrame(++registered);
    EXPECT_EQ(map.retired_rings(), 2u);
    for (int i = 0; i < 84; ++i, ++k) {
      map.Add(2, RingAt(k, i < 24 ? 84.0 : 92.0, 0.3, 3));
      map.EndFrame(++registered);
    }
    EXPECT_EQ(map.revisits(), 1u);
    return map.Rings(registered);
  };
  const std::vector<RegisteredFold> rings = run(FusionOptions());
  ASSERT_EQ(rings.size(), 2u);
  EXPECT_EQ(rings[0].label, 0);
  EXPECT_EQ(rings[0].observations, 30);
  EXPECT_EQ(rings[1].label, 1);
  EXPECT_EQ(rings[1].observations, 30 + 84);
  EXPECT_EQ(rings[1].last_frame, 153);
}

// A fold seen briefly (10 frames, its ring 20 mm across), retired, and seen again for longer (30
// frames) at 21 mm: the ring seen again is the stronger, and the model's ring is its geometry
// and length under the first label, with the counts of both.
TEST(FoldMapTest, AFoldSeenAgainTakesTheStrongerRingsGeometry) {
  FusionOptions options;
  options.retire_after_frames = 5;
  FoldMap map(options);
  size_t registered = 0;
  for (int64_t k = 0; k < 10; ++k) {
    map.Add(0, RingAt(k, 80.0, 0.3, 1));
    map.EndFrame(++registered);
  }
  for (int64_t k = 10; k < 20; ++k) map.EndFrame(++registered);
  ASSERT_EQ(map.retired_rings(), 1u);
  for (int64_t k = 20; k < 50; ++k) {
    FoldObservation o = RingAt(k, 80.0, 0.3, 2);
    for (Eigen::Vector3d& p : o.points_world_mm) p.head<2>() *= 21.0 / 20.0;
    map.Add(3, std::move(o));
    map.EndFrame(++registered);
  }
  EXPECT_EQ(map.revisits(), 1u);
  const std::vector<RegisteredFold> rings = map.Rings(registered);
  ASSERT_EQ(rings.size(), 1u);
  EXPECT_EQ(rings[0].label, 0);
  EXPECT_EQ(rings[0].first_frame, 0);
  EXPECT_EQ(rings[0].last_frame, 49);
  EXPECT_EQ(rings[0].observations, 40);
  EXPECT_NEAR(rings[0].circumference_mm, 2 * kPi * 21.0, 0.02 * 2 * kPi * 21.0);
  EXPECT_NEAR(rings[0].circumference_mm, PolylineLength(rings[0].points_world_mm, rings[0].closed), 1e-6);
}

// The retired rings never double one another (each was tested, and merged, when it retired),
// so the model's doubled-ring test need not compare them again: the model's rings pass the
// full test unchanged. Folds at 80, 140 and 200 mm are seen again under new labels, some as
// open arcs, some a little off where they were; the fold at 260 mm is seen first too small (a
// 13 mm ring: it lies within 0.35 of the 20 mm ring's radius from it, while the 20 mm ring lies
// 0.54 of the small one's from it) and later, more often, at its 20 mm: one fold, whichever of
// the two doubling tests holds.
TEST(FoldMapTest, TheModelsRingsPassTheFullDoubledRingTest) {
  FusionOptions options;
  options.retire_after_frames = 10;
  FoldMap map(options);
  size_t registered = 0;
  auto arc = [](FoldObservation o) {
    o.closed = false;
    o.points_world_mm.resize(o.points_world_mm.size() * 9 / 10);
    return o;
  };
  auto small = [](FoldObservation o) {
    for (Eigen::Vector3d& p : o.points_world_mm) p.head<2>() *= 13.0 / 20.0;
    return o;
  };
  int label = 0;
  for (int pass = 0; pass < 6; ++pass) {
    label += 3;
    const int frames = 15 + 5 * pass;
    for (int64_t k = 0; k < frames; ++k) {
      const int64_t frame = static_cast<int64_t>(registered);
      const double offset_mm = 1.5 * (pass % 3);
      map.Add(label, pass % 2 ? arc(RingAt(frame, 80.0 + offset_mm)) : RingAt(frame, 80.0 + offset_mm));
      map.Add(label + 1, RingAt(frame, 140.0 - offset_mm, 0.2, 7));
      if (pass >= 3) map.Add(label + 2, arc(RingAt(frame, 200.0 + offset_mm)));
      if (pass == 1) map.Add(label + 2, small(RingAt(frame, 260.0)));
      if (pass == 2) map.Add(label + 2, RingAt(frame, 260.0));
      map.EndFrame(++registered);
    }
    for (int k = 0; k < 12; ++k) map.EndFrame(++registered);  // everything retires
  }
  ASSERT_EQ(map.live_labels(), 0u);
  const std::vector<RegisteredFold> rings = map.Rings(registered);
  ASSERT_EQ(rings.size(), 4u);
  std::vector<double> residuals(rings.size(), 0.0);
  const std::vector<RegisteredFold> full =
      DropDoubledRings(rings, residuals, options.max_duplicate_distance_fraction);
  ASSERT_EQ(full.size(), rings.size());
  for (size_t i = 0; i < rings.size(); ++i) EXPECT_EQ(full[i].label, rings[i].label);
}

// A far fold whose brightness depth errs by up to 30 % from frame to frame, each point on its
// ray from the camera: the observations disagree along the rays (as much as 0.4 of the ring's
// radius in 3D) but not across them, so the ring stays; an edge that moves across the rays as
// much is dropped.
TEST(FuseModelRingsTest, DepthErrorsAlongTheRaysDoNotDropARing) {
  std::map<int, std::vector<FoldObservation>> observations;
  for (int k = 0; k < 10; ++k) {
    FoldObservation fold, edge;
    fold.frame_index = edge.frame_index = k;
    fold.closed = edge.closed = true;
    const double depth_factor = 0.7 + 0.6 * k / 9.0;          // along each ray
    const Eigen::Vector3d across(0.4 * 9.0 * (k % 2 ? 1 : -1), 0.0, 0.0);  // 0.4 radius
    for (int i = 0; i < 180; ++i) {
      const double az = 2 * kPi * i / 180;
      const Eigen::Vector3d p(9.0 * std::cos(az), 9.0 * std::sin(az), 120.0);
      fold.points_world_mm.push_back(p * depth_factor);
      edge.points_world_mm.push_back(p + Eigen::Vector3d(0.0, 0.0, 30.0) + across);
    }
    observations[0].push_back(fold);
    observations[1].push_back(edge);
  }
  const std::vector<RegisteredFold> rings = FuseModelRings(observations, 10, FusionOptions{});
  ASSERT_EQ(rings.size(), 1u);
  EXPECT_EQ(rings[0].label, 0);
  EXPECT_LT(MeasureRing(FuseFold(0, observations[0], FusionOptions{}, nullptr), observations[0]).residual,
            FusionOptions().max_fusion_residual);
}

}  // namespace
}  // namespace haustra
