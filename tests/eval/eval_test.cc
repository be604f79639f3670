// Every metric of core/eval on cases whose answer is known by hand.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/camera.h"
#include "core/common/geometry.h"
#include "core/common/statistics.h"
#include "core/eval/metrics.h"
#include "core/eval/report.h"
#include "core/io/folds_json.h"
#include "core/io/sequence_reader.h"
#include "core/io/sequence_writer.h"
#include "core/io/tum.h"

namespace haustra::eval {
namespace {

using ::testing::HasSubstr;
constexpr double kDeg = M_PI / 180.0;

// A circle of radius r around the optical axis at depth z (camera coordinates).
Points3d Circle(double radius_mm, double z_mm, int n = 90) {
  Points3d pts;
  for (int i = 0; i < n; ++i) {
    const double a = 2.0 * M_PI * i / n;
    pts.emplace_back(radius_mm * std::cos(a), radius_mm * std::sin(a), z_mm);
  }
  return pts;
}

Points3d Scaled(const Points3d& pts, double s) {
  Points3d out = pts;
  for (Eigen::Vector3d& p : out) p *= s;
  return out;
}

Camera WideCamera() {
  absl::StatusOr<Camera> cam = Camera::Equidistant(400, 400, 170.0, 200.0);
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

// A GT world frame that is not the reference camera, to exercise the transforms.
const Eigen::Isometry3d kWorldFromRef =
    MakeIsometry(Eigen::Vector3d(0.3, -0.2, 0.5), Eigen::Vector3d(100.0, -50.0, 20.0));

// GT rings given in reference-camera coordinates, moved into the GT world.
io::FoldSet GtFolds(const std::vector<Points3d>& rings_in_ref, const std::vector<bool>& closed) {
  io::FoldSet folds;
  for (size_t k = 0; k < rings_in_ref.size(); ++k) {
    FoldRing f;
    f.label = static_cast<int>(k);
    f.points_world_mm = Transform(kWorldFromRef, rings_in_ref[k]);
    f.closed = closed.empty() ? true : closed[k];
    f.circumference_mm = PolylineLength(f.points_world_mm, f.closed);
    folds.folds.push_back(f);
  }
  return folds;
}

// In-memory ground truth: n frames at 0.2 s, GT poses world_from_ref * ref_from_frame(i), GT
// rings given in reference-camera coordinates.
GroundTruth MakeTruth(const std::vector<Eigen::Isometry3d>& ref_from_frame,
                      const std::vector<Points3d>& rings_in_ref,
                      const std::vector<bool>& closed = {}) {
  GroundTruth truth;
  truth.name = "hand";
  truth.source = "in-memory";
  truth.camera = WideCamera();
  truth.world_from_cam.emplace();
  for (size_t i = 0; i < ref_from_frame.size(); ++i) {
    truth.frame_timestamps_s.push_back(0.2 * i);
    truth.world_from_cam->push_back(kWorldFromRef * ref_from_frame[i]);
  }
  truth.folds = GtFolds(rings_in_ref, closed);
  return truth;
}

// The same truth as a sequence's metadata (no folder behind it, no depth).
io::Sequence MakeSequence(const std::vector<Eigen::Isometry3d>& ref_from_frame,
                          const std::vector<Points3d>& rings_in_ref) {
  io::Sequence seq;
  seq.dir = "in-memory";
  seq.info.name = "hand";
  seq.camera = WideCamera();
  std::vector<io::PoseStamped> poses;
  for (size_t i = 0; i < ref_from_frame.size(); ++i) {
    seq.frames.push_back(io::FrameEntry{static_cast<int>(i), 0.2 * i, ""});
    poses.push_back(io::PoseStamped{0.2 * i, kWorldFromRef * ref_from_frame[i]});
  }
  seq.gt_poses = poses;
  seq.gt_folds = GtFolds(rings_in_ref, {});
  return seq;
}

// A ring seen from a camera: its points in camera coordinates.
FoldRing CamRing(const Points3d& points_in_cam, bool closed = true) {
  FoldRing ring;
  ring.points_world_mm = points_in_cam;
  ring.closed = closed;
  return ring;
}

// Reconstruction trajectory: world = reference camera (frame 0), translations scaled by s.
std::vector<io::PoseStamped> Trajectory(const std::vector<Eigen::Isometry3d>& ref_from_frame,
                                        double s) {
  std::vector<io::PoseStamped> out;
  for (size_t i = 0; i < ref_from_frame.size(); ++i) {
    Eigen::Isometry3d p = ref_from_frame[i];
    p.translation() *= s;
    out.push_back(io::PoseStamped{0.2 * i, p});
  }
  return out;
}

io::FoldSet RecFolds(const std::vector<Points3d>& rings, std::vector<int> ids = {}) {
  io::FoldSet set;
  set.scale = "relative";
  for (size_t k = 0; k < rings.size(); ++k) {
    FoldRing f;
    f.label = ids.empty() ? static_cast<int>(100 + k) : ids[k];
    f.points_world_mm = rings[k];
    f.closed = true;
    set.folds.push_back(f);
  }
  return set;
}

// Straight motion along z, step_mm per frame, with a slow yaw.
std::vector<Eigen::Isometry3d> Forward(int n, double step_mm, double yaw_deg_per_frame = 0.0) {
  std::vector<Eigen::Isometry3d> out;
  for (int i = 0; i < n; ++i) {
    out.push_back(MakeIsometry(Eigen::Vector3d(0, yaw_deg_per_frame * i * kDeg, 0),
                               Eigen::Vector3d(0, 0, step_mm * i)));
  }
  return out;
}

const std::vector<Points3d> kGtRings = {Circle(20, 30), Circle(22, 50), Circle(18, 70),
                                        Circle(25, 90)};

// ---- pieces --------------------------------------------------------------------------

TEST(FoldGeometry, DepthAndCircumferenceOfACircle) {
  const Points3d ring = Circle(20.0, 40.0, 360);
  EXPECT_NEAR(FoldDepthMm(ring, true), 40.0, 1e-9);
  EXPECT_NEAR(FoldCircumferenceMm(ring), 360 * 2 * 20.0 * std::sin(M_PI / 360), 1e-9);
  // Uneven point spacing does not pull the centroid: it is taken over the arc length. A
  // tilted square ring (z = 40 + x / 2) with 20 extra points crowded on its x = +10 side: the
  // plain point mean sits deeper, the arc-length centroid stays at 40.
  Points3d square = {{10, 10, 0}, {-10, 10, 0}, {-10, -10, 0}, {10, -10, 0}};
  for (int i = 1; i <= 20; ++i) square.emplace_back(10, -10 + 20.0 * i / 21.0, 0);
  double mean_z = 0.0;
  for (Eigen::Vector3d& p : square) {
    p.z() = 40.0 + 0.5 * p.x();
    mean_z += p.z() / square.size();
  }
  EXPECT_GT(mean_z, 44.0);
  EXPECT_NEAR(FoldDepthMm(square, true), 40.0, 1e-9);
}

TEST(Visibility, EightyPercentThreshold) {
  absl::StatusOr<Camera> cam =
      Camera::Create(CameraModel::kPinhole, 100, 100, 50, 50, 49.5, 49.5, {});
  ASSERT_TRUE(cam.ok());
  auto ring_with = [](int seen) {
    Points3d pts;
    for (int i = 0; i < 100; ++i) {
      // Seen points inside the image; the rest behind the camera.
      pts.emplace_back(0.1 * (i % 10), 0.1 * (i / 10), i < seen ? 20.0 : -20.0);
    }
    return pts;
  };
  EXPECT_DOUBLE_EQ(VisibleFraction(*cam, ring_with(79)), 0.79);
  EXPECT_FALSE(IsRingVisible(*cam, ring_with(79), 0.8));
  EXPECT_TRUE(IsRingVisible(*cam, ring_with(81), 0.8));
  // Points in front but outside the image do not count either.
  Points3d outside = ring_with(100);
  for (int i = 0; i < 21; ++i) outside[i].x() = 100.0;  // projects far right of the image
  EXPECT_DOUBLE_EQ(VisibleFraction(*cam, outside), 0.79);
  // A fisheye that sees beyond 180 degrees still does not count points behind its lens plane.
  absl::StatusOr<Camera> fisheye = Camera::Equidistant(400, 400, 200.0, 200.0);
  ASSERT_TRUE(fisheye.ok());
  const Eigen::Vector3d behind(std::sin(95 * kDeg), 0.0, std::cos(95 * kDeg));
  ASSERT_TRUE(fisheye->Sees(behind));
  EXPECT_DOUBLE_EQ(VisibleFraction(*fisheye, {behind, Eigen::Vector3d(0, 0, 1)}), 0.5);
  // Nor do points that the mask hides.
  cv::Mat mask(100, 100, CV_8UC1, cv::Scalar(255));
  mask.colRange(0, 50).setTo(0);
  absl::StatusOr<Camera> masked =
      Camera::Create(CameraModel::kPinhole, 100, 100, 50, 50, 49.5, 49.5, {}, 0.0, mask);
  ASSERT_TRUE(masked.ok());
  Points3d half = {{-5, 0, 20}, {5, 0, 20}};
  EXPECT_DOUBLE_EQ(VisibleFraction(*masked, half), 0.5);
}

// Two coaxial cones: at every azimuth the paired rays are exactly (alpha' - alpha) apart.
TEST(RingAngle, CoaxialConesDifferByTheirHalfAngles) {
  const EvalOptions opts;
  const double alpha = std::atan(20.0 / 40.0);
  const Points3d gt = Circle(20.0, 40.0);
  const Points3d rec3 = Circle(40.0 * std::tan(alpha + 3.0 * kDeg), 40.0);
  std::optional<double> a = RingAngleDeg(gt, true, rec3, true, opts);
  ASSERT_TRUE(a.has_value());
  // Chords of a 90-gon bend the rays slightly; the cones' difference holds to ~0.01 deg.
  EXPECT_NEAR(*a, 3.0, 0.02);
  // Scale does not change rays: the same ring at half size is 0 degrees off.
  a = RingAngleDeg(gt, true, Scaled(gt, 0.5), true, opts);
  ASSERT_TRUE(a.has_value());
  EXPECT_NEAR(*a, 0.0, 1e-9);
  // A half ring (open) pairs with half of the azimuths and lies on the GT rays.
  Points3d half(gt.begin(), gt.begin() + 46);
  a = RingAngleDeg(gt, true, Scaled(half, 2.0), false, opts);
  ASSERT_TRUE(a.has_value());
  EXPECT_NEAR(*a, 0.0, 1e-9);
}

// A closed ring that passes beside a small GT ring (a far fold seen off-centre) pairs with it
// on a few azimuths only, at a small angle: it does not line up with it, so no angle.
TEST(RingAngle, AClosedRingBesideASmallRingDoesNotLineUpWithIt) {
  EvalOptions opts;
  // GT: a ring of 2.8 deg angular radius centred 16 deg off the optical axis (at 300 mm); rec:
  // a ring of 13 deg radius around the axis (at 80 mm), whose edge passes ~1 deg from it.
  Points3d gt;
  const Eigen::Vector3d centre =
      300.0 * Eigen::Vector3d(std::sin(16.0 * kDeg), 0.0, std::cos(16.0 * kDeg));
  const Eigen::Vector3d u = Eigen::Vector3d(std::cos(16.0 * kDeg), 0.0, -std::sin(16.0 * kDeg));
  for (int i = 0; i < 90; ++i) {
    const double a = 2.0 * M_PI * i / 90;
    gt.push_back(centre + 300.0 * std::tan(2.8 * kDeg) *
                              (std::cos(a) * u + std::sin(a) * Eigen::Vector3d::UnitY()));
  }
  const Points3d rec = Circle(80.0 * std::tan(13.0 * kDeg), 80.0);
  opts.min_closed_paired_fraction = 0.0;  // the partial pairing alone: a small angle
  const std::optional<double> partial = RingAngleDeg(gt, true, rec, true, opts);
  ASSERT_TRUE(partial.has_value());
  EXPECT_LT(*partial, 4.0);
  opts = EvalOptions{};  // the default: a closed ring must cross 75 % of the GT's azimuths
  EXPECT_FALSE(RingAngleDeg(gt, true, rec, true, opts).has_value());
  // Marked open (a partial arc), it is paired on the azimuths it covers, as before.
  EXPECT_TRUE(RingAngleDeg(gt, true, rec, false, opts).has_value());
}

TEST(MatchRings, NearestWithinFourDegreesOnePerGt) {
  const EvalOptions opts;
  const double alpha = std::atan(20.0 / 40.0);
  const std::vector<FoldRing> gt = {CamRing(Circle(20.0, 40.0))};
  const FoldRing off3 = CamRing(Circle(40.0 * std::tan(alpha + 3.0 * kDeg), 40.0));
  const FoldRing off2 = CamRing(Circle(40.0 * std::tan(alpha - 2.0 * kDeg), 40.0));
  const FoldRing off5 = CamRing(Circle(40.0 * std::tan(alpha + 5.0 * kDeg), 40.0));

  std::vector<RingMatch> m = MatchRings(gt, {off5}, opts);
  EXPECT_TRUE(m.empty()) << "a ring 5 degrees off must not match";
  m = MatchRings(gt, {off3}, opts);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_NEAR(m[0].angle_deg, 3.0, 0.02);
  // Both within 4 degrees: the GT ring keeps the nearer (2 degrees, index 1).
  m = MatchRings(gt, {off3, off2, off5}, opts);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].rec, 1);
  EXPECT_NEAR(m[0].angle_deg, 2.0, 0.02);
}

TEST(MatchRings, TooFewPointsOrBehindIsNotMatched) {
  const EvalOptions opts;
  const std::vector<FoldRing> gt = {CamRing(Circle(20.0, 40.0))};
  EXPECT_TRUE(MatchRings(gt, {CamRing(Circle(20.0, 40.0, 7))}, opts).empty());
  EXPECT_EQ(MatchRings(gt, {CamRing(Circle(20.0, 40.0, 8))}, opts).size(), 1u);
  // Behind the camera: the same rays reversed.
  EXPECT_TRUE(MatchRings(gt, {CamRing(Scaled(Circle(20.0, 40.0), -1.0))}, opts).empty());
  EXPECT_TRUE(
      MatchRings({CamRing(Scaled(Circle(20.0, 40.0), -1.0))}, {CamRing(Circle(20.0, 40.0))}, opts)
          .empty());
}

TEST(Ate, Sim3RemovesSimilarityAndKnownOffsetGivesKnownRmse) {
  Points3d gt;
  for (int i = 0; i < 10; ++i) gt.emplace_back(3.0 * i, std::sin(0.5 * i) * 10.0, 0.2 * i * i);
  const Eigen::Isometry3d t =
      MakeIsometry(Eigen::Vector3d(0.4, 1.1, -0.7), Eigen::Vector3d(5.0, -3.0, 12.0));
  Points3d est;
  for (const auto& p : gt) est.push_back(t * (0.3 * p));
  absl::StatusOr<AteResult> a = ComputeAte(est, gt, true);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_NEAR(a->rmse_mm, 0.0, 1e-9);
  EXPECT_NEAR(a->scale, 1.0 / 0.3, 1e-9);
  // Rigid but not scaled: SE(3) leaves a residual, Sim(3) does not.
  EXPECT_GT(ComputeAte(est, gt, false)->rmse_mm, 1.0);

  // Square with a +-1 mm saddle in z (orthogonal to every similarity's first-order motion):
  // SE(3) keeps the identity, RMSE 1; Sim(3) shrinks by 50/51, RMSE sqrt(50/51).
  const Points3d square = {{0, 0, 0}, {10, 0, 0}, {0, 10, 0}, {10, 10, 0}};
  const Points3d saddle = {{0, 0, 1}, {10, 0, -1}, {0, 10, -1}, {10, 10, 1}};
  absl::StatusOr<AteResult> se3 = ComputeAte(saddle, square, false);
  ASSERT_TRUE(se3.ok()) << se3.status();
  EXPECT_NEAR(se3->rmse_mm, 1.0, 1e-9);
  absl::StatusOr<AteResult> sim3 = ComputeAte(saddle, square, true);
  ASSERT_TRUE(sim3.ok()) << sim3.status();
  EXPECT_NEAR(sim3->scale, 50.0 / 51.0, 1e-9);
  EXPECT_NEAR(sim3->rmse_mm, std::sqrt(50.0 / 51.0), 1e-9);

  EXPECT_FALSE(ComputeAte({{0, 0, 0}, {1, 0, 0}}, {{0, 0, 0}, {1, 0, 0}}, true).ok());
}

TEST(DenseDepth, HandMadeMaps) {
  // Estimate = half the truth: median scaling makes it exact.
  cv::Mat gt = (cv::Mat_<float>(2, 2) << 10, 20, 40, 0);
  absl::StatusOr<DepthFrameErrors> e = EvaluateDepthFrame(gt * 0.5, gt, cv::Mat(), 100.0);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->valid_px, 3);  // gt = 0 is unknown
  EXPECT_NEAR(e->median_scale, 2.0, 1e-12);
  EXPECT_NEAR(e->abs_rel, 0.0, 1e-12);
  EXPECT_NEAR(e->rmse_mm, 0.0, 1e-12);
  EXPECT_DOUBLE_EQ(e->delta_1_25, 1.0);

  // gt 10 10 10, est 10 10 20 (+ a masked pixel and one beyond the cap): median s = 1;
  // AbsRel = 1/3, RMSE = sqrt(100/3), delta = 2/3.
  cv::Mat gt2 = (cv::Mat_<float>(1, 5) << 10, 10, 10, 10, 150);
  cv::Mat est2 = (cv::Mat_<float>(1, 5) << 10, 10, 20, 500, 150);
  cv::Mat mask = (cv::Mat_<uint8_t>(1, 5) << 255, 255, 255, 0, 255);
  e = EvaluateDepthFrame(est2, gt2, mask, 100.0);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->valid_px, 3);
  EXPECT_NEAR(e->median_scale, 1.0, 1e-12);
  EXPECT_NEAR(e->abs_rel, 1.0 / 3.0, 1e-12);
  EXPECT_NEAR(e->rmse_mm, std::sqrt(100.0 / 3.0), 1e-12);
  EXPECT_NEAR(e->delta_1_25, 2.0 / 3.0, 1e-12);

  // Even count: the median is the mean of the middle two, (10 + 20) / 2 = 15 vs 15.
  cv::Mat gt3 = (cv::Mat_<float>(1, 4) << 10, 10, 20, 20);
  cv::Mat est3 = (cv::Mat_<float>(1, 4) << 1, 1, 2, 2);
  e = EvaluateDepthFrame(est3, gt3, cv::Mat(), 0.0);
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(e->median_scale, 10.0, 1e-12);

  // The cap clips scaled estimates: gt 90, est 200 with s = 1 scored as 100.
  cv::Mat gt4 = (cv::Mat_<float>(1, 3) << 50, 50, 90);
  cv::Mat est4 = (cv::Mat_<float>(1, 3) << 50, 50, 200);
  e = EvaluateDepthFrame(est4, gt4, cv::Mat(), 100.0);
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(e->rmse_mm, std::sqrt(100.0 / 3.0), 1e-12);

  EXPECT_FALSE(EvaluateDepthFrame(cv::Mat::zeros(2, 2, CV_32F), gt, cv::Mat(), 100.0).ok());
}

// ---- Evaluate --------------------------------------------------------------------------

TEST(EvaluateFolds, HalfScaleReconstructionHasZeroErrorAfterFoldScale) {
  const auto motion = Forward(5, 2.0, 1.0);
  const GroundTruth truth = MakeTruth(motion, kGtRings);
  Reconstruction rec;
  rec.trajectory = Trajectory(motion, 0.5);
  std::vector<Points3d> rings;
  for (const auto& r : kGtRings) rings.push_back(Scaled(r, 0.5));
  rec.folds = RecFolds(rings);
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const FoldMetrics& f = report->folds;
  ASSERT_TRUE(f.available);
  EXPECT_EQ(f.gt_folds, 4);
  EXPECT_EQ(f.visible, 4);
  EXPECT_EQ(f.matched, 4);
  EXPECT_EQ(f.failures, 0);
  EXPECT_NEAR(f.scale, 2.0, 1e-9);
  EXPECT_EQ(f.scale_source, "fold 0# (gt id 0)");
  EXPECT_TRUE(f.rows[0].scale_reference);
  EXPECT_FALSE(f.rows[0].scored);
  EXPECT_EQ(f.scored_depth, 3);  // 0# gives the scale and is not scored
  EXPECT_EQ(f.scored_circumference, 3);
  for (const FoldRow& row : f.rows) {
    EXPECT_EQ(row.rec_id, 100 + row.gt_id);
    EXPECT_NEAR(row.depth_error_pct, 0.0, 1e-9);
    EXPECT_NEAR(row.circumference_error_pct, 0.0, 1e-9);
  }
  EXPECT_NEAR(f.rows[2].depth_gt_mm, 70.0, 1e-9);
  EXPECT_NEAR(f.depth_mad_mm, 0.0, 1e-9);

  const MotionMetrics& m = report->motion;
  ASSERT_TRUE(m.available);
  EXPECT_EQ(m.scale_source, "fold 0#");
  EXPECT_NEAR(m.translation_error_mm, 0.0, 1e-9);
  EXPECT_NEAR(m.rotation_error_deg, 0.0, 1e-9);
  ASSERT_TRUE(m.translation_error_pct.has_value());
  EXPECT_NEAR(*m.translation_error_pct, 0.0, 1e-9);
  EXPECT_NEAR(m.rotation_gt_deg, 4.0, 1e-9);
  const TrajectoryMetrics& t = report->trajectory;
  EXPECT_EQ(t.frames_reconstructed, 5);
  ASSERT_TRUE(t.ate_sim3.has_value());
  EXPECT_NEAR(t.ate_sim3->rmse_mm, 0.0, 1e-9);
  EXPECT_NEAR(t.ate_sim3->scale, 2.0, 1e-9);
  ASSERT_TRUE(t.ate_se3_scaled.has_value());
  EXPECT_NEAR(t.ate_se3_scaled->rmse_mm, 0.0, 1e-9);
  EXPECT_FALSE(t.ate_se3.has_value());  // not metric
  EXPECT_NEAR(t.travel_gt_mm, 8.0, 1e-9);
  EXPECT_NEAR(t.travel_error_mm, 0.0, 1e-9);
  EXPECT_NEAR(t.rpe_translation_rmse_mm, 0.0, 1e-9);
}

// Each GT ring's separation in the reference image from the nearest other GT ring: the four
// coaxial circles sampled at the same angles project (equidistant: f = 2 x 200 px / 170 deg) to
// circles of radius f atan(R / z), so each one's separation is the gap to the nearest other radius.
TEST(EvaluateFolds, ImageSeparationIsTheGapToTheNearestGtRing) {
  const auto motion = Forward(3, 2.0);
  const GroundTruth truth = MakeTruth(motion, kGtRings);
  Reconstruction rec;
  rec.trajectory = Trajectory(motion, 1.0);
  rec.folds = RecFolds(kGtRings);
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const double f_px = 2.0 * 200.0 / (170.0 * M_PI / 180.0);
  std::vector<double> radius_px;
  for (const Points3d& ring : kGtRings) radius_px.push_back(f_px * std::atan(ring[0].head<2>().norm() / ring[0].z()));
  ASSERT_EQ(report->folds.rows.size(), kGtRings.size());
  for (size_t g = 0; g < kGtRings.size(); ++g) {
    double gap = std::numeric_limits<double>::infinity();
    for (size_t h = 0; h < kGtRings.size(); ++h)
      if (h != g) gap = std::min(gap, std::abs(radius_px[g] - radius_px[h]));
    ASSERT_TRUE(report->folds.rows[g].image_separation_px.has_value()) << "gt " << g;
    EXPECT_NEAR(*report->folds.rows[g].image_separation_px, gap, 1e-6) << "gt " << g;
  }
  // Rings 2 and 3 (18 mm at 70 mm, 25 mm at 90 mm) lie 2.6 px apart; ring 0 is 23.4 px from ring 1.
  EXPECT_NEAR(*report->folds.rows[2].image_separation_px, 2.60, 0.01);
  EXPECT_NEAR(*report->folds.rows[0].image_separation_px, 23.39, 0.01);
}

TEST(EvaluateFolds, RingTenPercentTooDeepGivesTenPercent) {
  const auto motion = Forward(3, 2.0);
  const GroundTruth truth = MakeTruth(motion, kGtRings);
  Reconstruction rec;
  rec.trajectory = Trajectory(motion, 0.5);
  std::vector<Points3d> rings;
  for (const auto& r : kGtRings) rings.push_back(Scaled(r, 0.5));
  rings[2] = Scaled(rings[2], 1.1);  // same rays, 10 % deeper and 10 % larger
  rec.folds = RecFolds(rings);
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const FoldMetrics& f = report->folds;
  EXPECT_EQ(f.matched, 4);
  EXPECT_NEAR(f.rows[2].depth_rec_mm, 77.0, 1e-9);
  EXPECT_NEAR(f.rows[2].depth_abs_diff_mm, 7.0, 1e-9);
  EXPECT_NEAR(f.rows[2].depth_error_pct, 10.0, 1e-9);
  EXPECT_NEAR(f.rows[2].circumference_error_pct, 10.0, 1e-9);
  EXPECT_NEAR(f.rows[1].depth_error_pct, 0.0, 1e-9);
  EXPECT_NEAR(f.depth_mad_mm, 7.0 / 3.0, 1e-9);
  EXPECT_NEAR(f.depth_error_pct_mean, 10.0 / 3.0, 1e-9);
  EXPECT_NEAR(f.circumference_mad_mm, 0.1 * FoldCircumferenceMm(kGtRings[2]) / 3.0, 1e-9);
}

TEST(EvaluateFolds, MetricScaleScoresEveryFoldAndMissingFoldIsAFailure) {
  const auto motion = Forward(3, 2.0);
  const GroundTruth truth = MakeTruth(motion, kGtRings);
  Reconstruction rec;
  rec.trajectory = Trajectory(motion, 1.0);
  rec.metric_scale = true;
  // Folds 0..2, fold 0 5 % too near; fold 3 not found; plus a stray ring that matches nothing.
  rec.folds = RecFolds({Scaled(kGtRings[0], 0.95), kGtRings[1], kGtRings[2], Circle(30.0, 10.0)});
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const FoldMetrics& f = report->folds;
  EXPECT_EQ(f.scale_source, "metric");
  EXPECT_DOUBLE_EQ(f.scale, 1.0);
  EXPECT_EQ(f.visible, 4);
  EXPECT_EQ(f.matched, 3);
  EXPECT_EQ(f.failures, 1);
  EXPECT_EQ(f.rec_unmatched, 1);
  EXPECT_FALSE(f.rows[3].rec_id.has_value());
  EXPECT_EQ(f.scored_depth, 3);  // all matched folds, 0# included
  EXPECT_NEAR(f.rows[0].depth_error_pct, 5.0, 1e-9);
  EXPECT_NEAR(f.depth_error_pct_mean, 5.0 / 3.0, 1e-9);
  ASSERT_TRUE(report->trajectory.ate_se3.has_value());
  EXPECT_NEAR(report->trajectory.ate_se3->rmse_mm, 0.0, 1e-9);
  const std::string tables = FormatPaperTables(*report);
  EXPECT_THAT(tables, HasSubstr("NOT FOUND"));
  EXPECT_THAT(tables, HasSubstr("source: metric"));
}

TEST(EvaluateFolds, OpenRingScoredOnDepthOnlyAndInvisibleRingsCounted) {
  const auto motion = Forward(3, 2.0);
  // GT fold 1 is open; GT fold 2 lies mostly outside the 170 degree field of view (a wide
  // ring close to the lens: 85 % of the angle beyond 85 degrees).
  std::vector<Points3d> gt = {kGtRings[0], kGtRings[1], Circle(40.0, 2.0)};
  const GroundTruth truth = MakeTruth(motion, gt, {true, false, true});
  Reconstruction rec;
  rec.trajectory = Trajectory(motion, 1.0);
  rec.metric_scale = true;
  rec.folds = RecFolds({kGtRings[0], Scaled(kGtRings[1], 1.2)});
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const FoldMetrics& f = report->folds;
  EXPECT_EQ(f.visible, 2);
  EXPECT_FALSE(f.rows[2].visible);
  EXPECT_EQ(f.failures, 0);  // the invisible fold is not a failure
  EXPECT_TRUE(f.rows[1].rec_id.has_value());
  EXPECT_FALSE(f.rows[1].circumference_scored);
  EXPECT_NEAR(f.rows[1].depth_error_pct, 20.0, 1e-9);
  EXPECT_EQ(f.scored_depth, 2);
  EXPECT_EQ(f.scored_circumference, 1);
}

TEST(EvaluateMotion, MotionErrorsAbsoluteAndPercent) {
  // GT ref_from_last: 20 mm forward, 10 degrees about y. Estimate (metric): 2 mm off in x,
  // 11 degrees: translation error 2 mm = 10 %, rotation 1 degree = 10 %.
  std::vector<Eigen::Isometry3d> gt = {
      Eigen::Isometry3d::Identity(),
      MakeIsometry(Eigen::Vector3d(0, 5 * kDeg, 0), Eigen::Vector3d(0, 0, 10)),
      MakeIsometry(Eigen::Vector3d(0, 10 * kDeg, 0), Eigen::Vector3d(0, 0, 20))};
  std::vector<Eigen::Isometry3d> est = gt;
  est[2] = MakeIsometry(Eigen::Vector3d(0, 11 * kDeg, 0), Eigen::Vector3d(2, 0, 20));
  GroundTruth truth = MakeTruth(gt, {});
  truth.folds.reset();
  Reconstruction rec;
  rec.trajectory = Trajectory(est, 1.0);
  rec.metric_scale = true;
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const MotionMetrics& m = report->motion;
  ASSERT_TRUE(m.available);
  EXPECT_EQ(m.ref_index, 0);
  EXPECT_EQ(m.last_index, 2);
  EXPECT_EQ(m.scale_source, "metric");
  EXPECT_NEAR(m.translation_error_mm, 2.0, 1e-9);
  EXPECT_NEAR(*m.translation_error_pct, 10.0, 1e-9);
  EXPECT_NEAR(m.rotation_error_deg, 1.0, 1e-9);
  EXPECT_NEAR(m.rotation_geodesic_error_deg, 1.0, 1e-9);
  EXPECT_NEAR(*m.rotation_error_pct, 10.0, 1e-9);
  EXPECT_NEAR(m.r_gt_deg.y(), 10.0, 1e-9);
  EXPECT_FALSE(report->folds.available);
}

TEST(EvaluateMotion, SmallMotionHasNoPercentAndSim3ScaleWithoutFolds) {
  // 0.5 mm and 0.3 degrees: below the thresholds, so only absolute errors.
  std::vector<Eigen::Isometry3d> gt = {
      Eigen::Isometry3d::Identity(),
      MakeIsometry(Eigen::Vector3d(0.15 * kDeg, 0, 0), Eigen::Vector3d(0.2, 0, 0.25)),
      MakeIsometry(Eigen::Vector3d(0.3 * kDeg, 0, 0), Eigen::Vector3d(0.3, 0.1, 0.4))};
  GroundTruth truth = MakeTruth(gt, {});
  truth.folds.reset();
  Reconstruction rec;
  rec.trajectory = Trajectory(gt, 0.25);  // relative scale, no folds: Sim(3) gives s = 4
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const MotionMetrics& m = report->motion;
  EXPECT_EQ(m.scale_source, "sim3");
  EXPECT_NEAR(m.scale, 4.0, 1e-9);
  EXPECT_NEAR(m.translation_error_mm, 0.0, 1e-9);
  EXPECT_FALSE(m.translation_error_pct.has_value());
  EXPECT_FALSE(m.rotation_error_pct.has_value());
  EXPECT_THAT(FormatPaperTables(*report), HasSubstr("n/a"));
}

TEST(EvaluateRpeAndTravel, RpeAndTravelDistance) {
  // GT 1 mm per frame, estimate 1.1 mm per frame (metric): RPE = 0.1 mm per frame of gap,
  // travel 9 mm true vs 9.9 mm: 0.9 mm, 10 %.
  const auto gt = Forward(10, 1.0);
  const auto est = Forward(10, 1.1);
  GroundTruth truth = MakeTruth(gt, {});
  truth.folds.reset();
  Reconstruction rec;
  rec.trajectory = Trajectory(est, 1.0);
  rec.metric_scale = true;
  EvalOptions opts;
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec, opts);
  ASSERT_TRUE(report.ok()) << report.status();
  const TrajectoryMetrics& t = report->trajectory;
  EXPECT_EQ(t.rpe_pairs, 9);
  EXPECT_NEAR(t.rpe_translation_rmse_mm, 0.1, 1e-9);
  EXPECT_NEAR(t.rpe_rotation_rmse_deg, 0.0, 1e-9);
  EXPECT_NEAR(t.travel_gt_mm, 9.0, 1e-9);
  EXPECT_NEAR(t.travel_est_mm, 9.9, 1e-9);
  EXPECT_NEAR(t.travel_error_mm, 0.9, 1e-9);
  EXPECT_NEAR(t.travel_error_pct, 10.0, 1e-9);
  opts.rpe_gap_frames = 3;
  report = Evaluate(truth, rec, opts);
  ASSERT_TRUE(report.ok());
  EXPECT_EQ(report->trajectory.rpe_pairs, 7);
  EXPECT_NEAR(report->trajectory.rpe_translation_rmse_mm, 0.3, 1e-9);
}

TEST(EvaluateFrameMatching, FramesMatchedByTimestampAndMissingFramesAreFailures) {
  const auto gt = Forward(5, 1.0);
  GroundTruth truth = MakeTruth(gt, {});
  truth.folds.reset();
  Reconstruction rec;
  rec.metric_scale = true;
  const auto full = Trajectory(gt, 1.0);
  // Frames 1, 2 (5e-5 s late: within tolerance), 4; frame 3 only 5e-4 s off (no match); one
  // line far from any frame.
  rec.trajectory = {full[1], full[2], full[3], full[4],
                    io::PoseStamped{100.0, full[4].world_from_cam}};
  rec.trajectory[1].timestamp_s += 5e-5;
  rec.trajectory[2].timestamp_s += 5e-4;
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const TrajectoryMetrics& t = report->trajectory;
  EXPECT_EQ(t.frames, 5);
  EXPECT_EQ(t.frames_reconstructed, 3);
  EXPECT_EQ(t.unmatched_lines, 2);
  // The reference is frame 1 (the first with a line): ref_from_last = 3 mm forward.
  EXPECT_EQ(report->motion.ref_index, 1);
  EXPECT_EQ(t.ref_index, 1);
  EXPECT_EQ(t.last_index, 4);
  EXPECT_NEAR(report->motion.translation_gt_mm, 3.0, 1e-9);
  EXPECT_NEAR(report->motion.translation_error_mm, 0.0, 1e-9);
  // Travel bridges the missing frame: 3 mm along a straight line either way.
  EXPECT_NEAR(t.travel_gt_mm, 3.0, 1e-9);
  EXPECT_NEAR(t.travel_error_mm, 0.0, 1e-9);
  EXPECT_EQ(t.rpe_pairs, 1);  // only 1 -> 2 has both frames
  EXPECT_THAT(FormatPaperTables(*report), HasSubstr("3 / 5 frames reconstructed"));

  rec.trajectory = {io::PoseStamped{50.0, Eigen::Isometry3d::Identity()}};
  EXPECT_EQ(Evaluate(truth, rec).status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST(EvaluateFrameMatching, ReferenceOtherThanFrameZeroMovesGtRingsIntoItsCamera) {
  // The reconstruction starts at frame 2 (4 mm along): GT rings appear 4 mm nearer to it.
  const auto motion = Forward(5, 2.0);
  const GroundTruth truth = MakeTruth(motion, kGtRings);
  Reconstruction rec;
  rec.metric_scale = true;
  const Eigen::Isometry3d ref_from_world = motion[2].inverse();
  for (int i = 2; i < 5; ++i)
    rec.trajectory.push_back(io::PoseStamped{0.2 * i, ref_from_world * motion[i]});
  std::vector<Points3d> rings;
  for (const auto& r : kGtRings) rings.push_back(Transform(ref_from_world, r));
  rec.folds = RecFolds(rings);
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->motion.ref_index, 2);
  EXPECT_EQ(report->folds.matched, 4);
  EXPECT_NEAR(report->folds.rows[0].depth_gt_mm, 26.0, 1e-9);
  EXPECT_NEAR(report->folds.depth_mad_mm, 0.0, 1e-9);
}

// ---- ground truth: in memory or from a sequence ------------------------------------------

TEST(GroundTruth, SequenceAdapterScoresAsTheTruthInMemory) {
  const auto motion = Forward(5, 2.0, 0.5);
  Reconstruction rec;
  rec.trajectory = Trajectory(motion, 0.5);
  std::vector<Points3d> rings;
  for (const auto& r : kGtRings) rings.push_back(Scaled(r, 0.5 * 1.05));
  rec.folds = RecFolds(rings);
  const io::Sequence seq = MakeSequence(motion, kGtRings);
  const GroundTruth truth = GroundTruthOf(seq);
  EXPECT_EQ(truth.name, "hand");
  EXPECT_EQ(truth.source, "in-memory");
  ASSERT_EQ(truth.frame_timestamps_s.size(), 5u);
  EXPECT_DOUBLE_EQ(truth.frame_timestamps_s[4], 0.8);
  ASSERT_TRUE(truth.world_from_cam.has_value());
  EXPECT_TRUE(truth.world_from_cam->back().isApprox((*seq.gt_poses)[4].world_from_cam));
  ASSERT_TRUE(truth.folds.has_value());
  EXPECT_EQ(truth.folds->folds.size(), kGtRings.size());
  EXPECT_FALSE(truth.depth_mm);  // the sequence has no gt/depth
  absl::StatusOr<EvalReport> from_seq = Evaluate(seq, rec);
  absl::StatusOr<EvalReport> in_memory = Evaluate(MakeTruth(motion, kGtRings), rec);
  ASSERT_TRUE(from_seq.ok()) << from_seq.status();
  ASSERT_TRUE(in_memory.ok()) << in_memory.status();
  EXPECT_EQ(from_seq->folds.matched, 4);
  EXPECT_EQ(ReportToJson(*from_seq), ReportToJson(*in_memory));
}

TEST(GroundTruth, InputsAreChecked) {
  GroundTruth truth = MakeTruth(Forward(3, 1.0), kGtRings);
  Reconstruction rec;
  rec.trajectory = Trajectory(Forward(3, 1.0), 1.0);
  truth.world_from_cam->pop_back();
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  EXPECT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(report.status().message(), HasSubstr("2 GT poses for 3 frames"));
  truth.frame_timestamps_s.clear();
  EXPECT_THAT(Evaluate(truth, rec).status().message(), HasSubstr("in-memory has no frames"));
  rec.trajectory.clear();
  EXPECT_EQ(Evaluate(MakeTruth(Forward(3, 1.0), {}), rec).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// Dense depth truth handed over in memory: frames without a map (NotFound) are not scored, other
// errors are returned.
TEST(GroundTruth, DenseDepthInMemory) {
  absl::StatusOr<Camera> cam = Camera::Create(CameraModel::kPinhole, 4, 2, 5, 5, 1.5, 0.5, {});
  ASSERT_TRUE(cam.ok());
  GroundTruth truth;
  truth.source = "memory";
  truth.camera = *cam;
  truth.frame_timestamps_s = {0.0, 0.2, 0.4};
  const cv::Mat gt0 = (cv::Mat_<float>(2, 4) << 10, 10, 10, 0, 20, 20, 20, 0);
  truth.depth_mm = [&](int frame) -> absl::StatusOr<cv::Mat> {
    if (frame == 0) return gt0;
    if (frame == 1) return absl::NotFoundError("no depth for frame 1");
    return absl::DataLossError("broken map");
  };
  Reconstruction rec;
  rec.trajectory = {io::PoseStamped{0.0, Eigen::Isometry3d::Identity()}};
  rec.depth = {DepthEstimate{0.0, gt0 / 3.0}, DepthEstimate{0.2, gt0}};
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_TRUE(report->depth.available);
  EXPECT_EQ(report->depth.frames_scored, 1);
  EXPECT_EQ(report->depth.estimates_unscored, 1);
  EXPECT_NEAR(report->depth.abs_rel, 0.0, 1e-6);
  EXPECT_FALSE(report->folds.available);  // no poses: no folds, motion or trajectory scores
  EXPECT_FALSE(report->motion.available);
  EXPECT_FALSE(report->trajectory.has_gt);
  rec.depth.push_back(DepthEstimate{0.4, gt0});
  EXPECT_EQ(Evaluate(truth, rec).status().code(), absl::StatusCode::kDataLoss);
}

TEST(EvaluateDenseDepth, DenseDepthThroughASequenceFolder) {
  const std::string dir =
      (std::filesystem::path(::testing::TempDir()) / "haustra_eval_test_depth").string();
  std::filesystem::remove_all(dir);
  absl::StatusOr<Camera> cam = Camera::Create(CameraModel::kPinhole, 4, 2, 5, 5, 1.5, 0.5, {});
  ASSERT_TRUE(cam.ok());
  absl::StatusOr<io::SequenceWriter> w =
      io::SequenceWriter::Create(dir, *cam, io::SequenceInfo{}, io::SequenceWriter::Options{});
  ASSERT_TRUE(w.ok()) << w.status();
  cv::Mat gt0 = (cv::Mat_<float>(2, 4) << 10, 10, 10, 0, 20, 20, 20, 0);
  cv::Mat gt1 = (cv::Mat_<float>(2, 4) << 10, 10, 10, 10, 10, 10, 10, 10);
  for (int i = 0; i < 2; ++i) {
    ASSERT_TRUE(w->AddFrame(cv::Mat(2, 4, CV_8UC1, cv::Scalar(100)), 0.2 * i,
                            Eigen::Isometry3d::Identity(), i == 0 ? gt0 : gt1)
                    .ok());
  }
  ASSERT_TRUE(w->Finish().ok());
  absl::StatusOr<io::Sequence> seq = io::ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  Reconstruction rec;
  rec.metric_scale = true;
  rec.trajectory = {io::PoseStamped{0.0, Eigen::Isometry3d::Identity()},
                    io::PoseStamped{0.2, Eigen::Isometry3d::Identity()}};
  // Frame 0: exact up to scale 3. Frame 1: one pixel of 8 twice too far (median 1 -> s = 10):
  // AbsRel 1/8, RMSE sqrt(100/8), delta 7/8.
  cv::Mat est1(2, 4, CV_32F, cv::Scalar(1.0f));
  est1.at<float>(1, 3) = 2.0f;
  rec.depth = {DepthEstimate{0.0, gt0 / 3.0}, DepthEstimate{0.2, est1}, DepthEstimate{7.0, gt0}};
  absl::StatusOr<EvalReport> report = Evaluate(*seq, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const DepthMetrics& d = report->depth;
  ASSERT_TRUE(d.available);
  EXPECT_EQ(d.frames_scored, 2);
  EXPECT_EQ(d.estimates_unscored, 1);
  EXPECT_NEAR(d.abs_rel, (0.0 + 1.0 / 8.0) / 2.0, 1e-6);
  EXPECT_NEAR(d.rmse_mm, (0.0 + std::sqrt(100.0 / 8.0)) / 2.0, 1e-5);
  EXPECT_NEAR(d.delta_1_25, (1.0 + 7.0 / 8.0) / 2.0, 1e-12);
}

TEST(Report, JsonCarriesTheNumbersAndScaleSources) {
  const auto motion = Forward(4, 2.0);
  const GroundTruth truth = MakeTruth(motion, kGtRings);
  Reconstruction rec;
  rec.trajectory = Trajectory(motion, 0.5);
  std::vector<Points3d> rings;
  for (const auto& r : kGtRings) rings.push_back(Scaled(r, 0.5));
  rings[3] = Scaled(rings[3], 0.9);
  rec.folds = RecFolds(rings);
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const nlohmann::json j = nlohmann::json::parse(ReportToJson(*report));
  EXPECT_EQ(j["folds"]["scale_source"], "fold 0# (gt id 0)");
  EXPECT_NEAR(j["folds"]["rows"][3]["depth_error_pct"].get<double>(), 10.0, 1e-9);
  EXPECT_EQ(j["folds"]["rows"][3]["rec_id"], 103);
  EXPECT_EQ(j["motion"]["scale_source"], "fold 0#");
  EXPECT_NEAR(j["trajectory"]["ate_sim3"]["rmse_mm"].get<double>(), 0.0, 1e-9);
  EXPECT_TRUE(j["trajectory"]["ate_se3"].is_null());
  EXPECT_EQ(j["trajectory"]["frames_reconstructed"], 4);
  const std::string tables = FormatPaperTables(*report);
  EXPECT_THAT(tables, HasSubstr("Table I/III"));
  EXPECT_THAT(tables, HasSubstr("Table II"));
  EXPECT_THAT(tables, HasSubstr("0#: scale reference"));
  EXPECT_THAT(tables, HasSubstr("Sim(3) Umeyama"));
}

TEST(Reconstruction, ReadFromFilesTakesTheScaleFlagFromFoldsJson) {
  const std::filesystem::path dir =
      std::filesystem::path(::testing::TempDir()) / "haustra_eval_test_rec";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto traj = Trajectory(Forward(3, 1.0), 1.0);
  ASSERT_TRUE(io::WriteTum((dir / "trajectory.tum").string(), traj).ok());
  io::FoldSet folds = RecFolds({kGtRings[0]});
  folds.scale = "metric";
  ASSERT_TRUE(io::WriteFoldsJson((dir / "folds.json").string(), folds).ok());
  absl::StatusOr<Reconstruction> rec =
      ReadReconstruction((dir / "trajectory.tum").string(), (dir / "folds.json").string());
  ASSERT_TRUE(rec.ok()) << rec.status();
  EXPECT_TRUE(rec->metric_scale);
  EXPECT_EQ(rec->trajectory.size(), 3u);
  EXPECT_EQ(rec->folds.folds.size(), 1u);
  folds.scale = "relative";
  ASSERT_TRUE(io::WriteFoldsJson((dir / "folds.json").string(), folds).ok());
  EXPECT_FALSE(ReadReconstruction((dir / "trajectory.tum").string(), (dir / "folds.json").string())
                   ->metric_scale);
  EXPECT_FALSE(ReadReconstruction((dir / "trajectory.tum").string())->metric_scale);
  EXPECT_THAT(ReadReconstruction((dir / "missing.tum").string()).status().message(),
              HasSubstr("missing.tum"));
}

// The shared SimCol3D sequence scored against its own GT, scaled by 0.5 and with depth maps
// scaled by 0.37: every error is zero and the Sim(3) scale is 2.
TEST(SharedData, SimCol3dGroundTruthAsReconstruction) {
  const std::string dir = std::string(HAUSTRA_SHARED_DATA_DIR) + "/real/simcol3d-10";
  if (!std::filesystem::exists(dir + "/camera.yaml")) {
    GTEST_SKIP() << "shared data not found at " << dir;
  }
  absl::StatusOr<io::Sequence> seq = io::ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  Reconstruction rec;
  const Eigen::Isometry3d ref_from_world = (*seq->gt_poses)[0].world_from_cam.inverse();
  for (size_t i = 0; i < seq->frames.size(); ++i) {
    Eigen::Isometry3d p = ref_from_world * (*seq->gt_poses)[i].world_from_cam;
    p.translation() *= 0.5;
    rec.trajectory.push_back(io::PoseStamped{seq->frames[i].timestamp_s, p});
    absl::StatusOr<cv::Mat> d = io::ReadGtDepth(*seq, static_cast<int>(i));
    ASSERT_TRUE(d.ok()) << d.status();
    rec.depth.push_back(DepthEstimate{seq->frames[i].timestamp_s, *d * 0.37});
  }
  absl::StatusOr<EvalReport> report = Evaluate(*seq, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->trajectory.frames_reconstructed, 10);
  EXPECT_FALSE(report->folds.available);  // SimCol3D has no fold rings
  EXPECT_EQ(report->motion.scale_source, "sim3");
  EXPECT_NEAR(report->motion.scale, 2.0, 1e-9);
  EXPECT_NEAR(report->trajectory.ate_sim3->rmse_mm, 0.0, 1e-9);
  EXPECT_NEAR(report->motion.translation_error_mm, 0.0, 1e-9);
  EXPECT_NEAR(report->trajectory.travel_error_mm, 0.0, 1e-9);
  ASSERT_TRUE(report->depth.available);
  EXPECT_EQ(report->depth.frames_scored, 10);
  EXPECT_NEAR(report->depth.abs_rel, 0.0, 1e-6);
  EXPECT_DOUBLE_EQ(report->depth.delta_1_25, 1.0);
}

// ---- front end and coverage ---------------------------------------------------------------

// A pinhole camera of 320 x 240 px: the lumen is right within 10 % of 240 = 24 px.
Camera Pinhole320x240() {
  absl::StatusOr<Camera> cam =
      Camera::Create(CameraModel::kPinhole, 320, 240, 200.0, 200.0, 159.5, 119.5, {});
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

FrameRecord Record(double timestamp_s, bool found, const Eigen::Vector2d& centre_px, bool posed,
                   std::optional<double> total_ms) {
  FrameRecord r;
  r.timestamp_s = timestamp_s;
  r.lumen_found = found;
  r.lumen_centre_px = centre_px;
  r.has_pose = posed;
  r.total_ms = total_ms;
  return r;
}

TEST(Quantile, InterpolatesBetweenOrderStatistics) {
  EXPECT_DOUBLE_EQ(Quantile({4.0, 1.0, 3.0, 2.0}, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(Quantile({4.0, 1.0, 3.0, 2.0}, 0.9), 3.7);  // h = 2.7: 3 + 0.7 (4 - 3)
  EXPECT_DOUBLE_EQ(Quantile({5.0}, 0.9), 5.0);
  EXPECT_DOUBLE_EQ(Quantile({1.0, 2.0}, 1.0), 2.0);
}

// Frames: 0 found 23.9 px from the truth (right), 1 found 24.1 px away (wrong), 2 out of view
// (not scored), 3 not found (wrong), 4 without lumen truth. Without poses in the truth: the
// trajectory and folds are unavailable, the front end is scored all the same.
TEST(SpearmanRho, RanksNotValues) {
  // Any increasing map of one side keeps rho; reversing the order flips its sign.
  EXPECT_NEAR(*SpearmanRho({1, 2, 3, 4}, {10, 200, 3000, 40000}), 1.0, 1e-12);
  EXPECT_NEAR(*SpearmanRho({1, 2, 3, 4}, {4, 3, 2, 1}), -1.0, 1e-12);
  // Ranks (1, 2, 3) and (1, 3, 2): 1 - 6 * 2 / (3 * 8) = 0.5.
  EXPECT_NEAR(*SpearmanRho({1, 2, 3}, {5, 9, 7}), 0.5, 1e-12);
  // Ties share their mean rank: a = (1, 2.5, 2.5, 4) against (1, 2, 3, 4): 4.5 / sqrt(4.5 * 5).
  EXPECT_NEAR(*SpearmanRho({0, 1, 1, 2}, {1, 2, 3, 4}), std::sqrt(4.5 / 5.0), 1e-12);
  EXPECT_FALSE(SpearmanRho({1, 2}, {1, 2}).has_value());
  EXPECT_FALSE(SpearmanRho({1, 1, 1}, {1, 2, 3}).has_value());
  EXPECT_FALSE(SpearmanRho({1, 2, 3}, {1, 2}).has_value());
}

TEST(FrontEnd, LumenRightWithinTenPercentOfTheShorterSide) {
  GroundTruth truth;
  truth.source = "memory";
  truth.camera = Pinhole320x240();
  truth.frame_timestamps_s = {0.0, 0.2, 0.4, 0.6, 0.8};
  const Eigen::Vector2d at(100.0, 80.0);
  truth.lumen = std::vector<io::LumenTruth>{{0, at, true, 150.0},
                                            {1, at, true, 150.0},
                                            {2, at, false, 150.0},
                                            {3, at, true, 150.0}};
  Reconstruction rec;
  rec.trajectory = {io::PoseStamped{0.0, Eigen::Isometry3d::Identity()}};
  rec.frames = {Record(0.0, true, at + Eigen::Vector2d(23.9, 0.0), true, 10.0),
                Record(0.2, true, at + Eigen::Vector2d(0.0, -24.1), true, 30.0),
                Record(0.4, true, at, false, 20.0), Record(0.6, false, at, false, 40.0),
                Record(0.8, true, at, false, std::nullopt)};
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const FrontEndMetrics& f = report->front_end;
  EXPECT_TRUE(f.available);
  EXPECT_EQ(f.frames, 5);
  EXPECT_EQ(f.frames_recorded, 5);
  EXPECT_EQ(f.lumen_found, 4);
  EXPECT_NEAR(*f.lumen_found_pct, 80.0, 1e-12);
  EXPECT_TRUE(f.lumen_truth_available);
  EXPECT_DOUBLE_EQ(f.lumen_right_radius_px, 24.0);
  EXPECT_EQ(f.lumen_truth_frames, 3);
  EXPECT_EQ(f.lumen_right, 1);
  EXPECT_NEAR(*f.lumen_right_pct, 100.0 / 3.0, 1e-12);
  EXPECT_EQ(f.lumen_centre_scored, 2);
  EXPECT_NEAR(*f.lumen_centre_error_median_px, 24.0, 1e-9);
  EXPECT_NEAR(*f.lumen_centre_error_p90_px, 23.9 + 0.9 * 0.2, 1e-9);
  EXPECT_EQ(f.posed, 2);
  EXPECT_NEAR(*f.posed_pct, 40.0, 1e-12);
  // Frame time: median of 10, 30, 20, 40 (frame 4 has no "total") and the slowest.
  EXPECT_EQ(f.frames_timed, 4);
  EXPECT_DOUBLE_EQ(*f.frame_time_median_ms, 25.0);
  EXPECT_DOUBLE_EQ(*f.frame_time_max_ms, 40.0);
  // No GT folds: recall and precision are unavailable, not 0.
  EXPECT_FALSE(f.fold_recall_pct.has_value());
  EXPECT_FALSE(f.fold_precision_pct.has_value());
  const nlohmann::json j = nlohmann::json::parse(ReportToJson(*report));
  EXPECT_NEAR(j["front_end"]["lumen_right_pct"].get<double>(), 100.0 / 3.0, 1e-9);
  EXPECT_TRUE(j["front_end"]["fold_recall_pct"].is_null());
  EXPECT_TRUE(j["front_end"]["fold_precision_pct"].is_null());
  EXPECT_DOUBLE_EQ(j["front_end"]["timings"]["frame_time_median_ms"].get<double>(), 25.0);
  EXPECT_DOUBLE_EQ(j["front_end"]["timings"]["frame_time_max_ms"].get<double>(), 40.0);
  const std::string tables = FormatPaperTables(*report);
  EXPECT_THAT(tables, HasSubstr("Front end and coverage"));
  EXPECT_THAT(tables, HasSubstr("within 24.0 px of gt/lumen.csv"));

  // The same frames on a wider image (shorter side 320 -> 32 px): frame 1 is right too.
  absl::StatusOr<Camera> wide =
      Camera::Create(CameraModel::kPinhole, 400, 320, 200.0, 200.0, 199.5, 159.5, {});
  ASSERT_TRUE(wide.ok());
  truth.camera = *wide;
  absl::StatusOr<EvalReport> wider = Evaluate(truth, rec);
  ASSERT_TRUE(wider.ok()) << wider.status();
  EXPECT_EQ(wider->front_end.lumen_right, 2);
}

// Without any pose the front end is still scored (a set where nothing was registered); without
// records it is not available.
TEST(FrontEnd, EmptyTrajectoryScoresTheFrontEndAlone) {
  GroundTruth truth;
  truth.source = "memory";
  truth.camera = Pinhole320x240();
  truth.frame_timestamps_s = {0.0, 0.2};
  Reconstruction rec;
  rec.frames = {Record(0.0, true, {1, 2}, false, 5.0), Record(0.2, false, {0, 0}, false, 7.0)};
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->trajectory.frames, 2);
  EXPECT_EQ(report->trajectory.frames_reconstructed, 0);
  EXPECT_NEAR(*report->front_end.lumen_found_pct, 50.0, 1e-12);
  EXPECT_NEAR(*report->front_end.posed_pct, 0.0, 1e-12);
  EXPECT_FALSE(report->front_end.lumen_truth_available);
  EXPECT_FALSE(report->front_end.lumen_right_pct.has_value());
  rec.frames.clear();
  EXPECT_EQ(Evaluate(truth, rec).status().code(), absl::StatusCode::kInvalidArgument);
  rec.trajectory = {io::PoseStamped{0.0, Eigen::Isometry3d::Identity()}};
  absl::StatusOr<EvalReport> no_records = Evaluate(truth, rec);
  ASSERT_TRUE(no_records.ok()) << no_records.status();
  EXPECT_FALSE(no_records->front_end.available);
  EXPECT_FALSE(no_records->front_end.lumen_found_pct.has_value());
  EXPECT_FALSE(no_records->front_end.frame_time_median_ms.has_value());
}

// GT folds at depths 30, 50 and 160 mm, all visible; the reconstruction finds the 30 and the
// 160 mm ones. Recall counts only the folds up to 150 mm: 1 of 2. Precision: 2 matched of the
// 3 rings of >= 8 points (a 7-point ring is not counted; a ring far from every GT ring is).
TEST(FrontEnd, FoldRecallWithinTheDepthLimitAndPrecisionOverLongRings) {
  const std::vector<Points3d> gt = {Circle(20, 30), Circle(22, 50), Circle(30, 160)};
  const auto motion = Forward(3, 1.0);
  const GroundTruth truth = MakeTruth(motion, gt);
  Reconstruction rec;
  rec.trajectory = Trajectory(motion, 1.0);
  rec.metric_scale = true;
  rec.folds = RecFolds({gt[0], gt[2], Circle(10, 40, 7), Circle(5, 100)});
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  ASSERT_TRUE(report->folds.rows[2].visible);
  EXPECT_EQ(report->folds.visible, 3);
  EXPECT_EQ(report->folds.matched, 2);
  EXPECT_EQ(report->folds.rec_rings, 4);
  const FrontEndMetrics& f = report->front_end;
  EXPECT_DOUBLE_EQ(f.recall_max_depth_mm, 150.0);
  EXPECT_EQ(f.fold_recall_gt, 2);
  EXPECT_EQ(f.fold_recall_matched, 1);
  EXPECT_NEAR(*f.fold_recall_pct, 50.0, 1e-12);
  EXPECT_EQ(f.fold_precision_rings, 3);
  EXPECT_EQ(f.fold_precision_matched, 2);
  EXPECT_NEAR(*f.fold_precision_pct, 200.0 / 3.0, 1e-12);
  // With the limit beyond 160 mm the far fold counts: 2 of 3.
  EvalOptions deeper;
  deeper.recall_max_depth_mm = 200.0;
  absl::StatusOr<EvalReport> deep = Evaluate(truth, rec, deeper);
  ASSERT_TRUE(deep.ok()) << deep.status();
  EXPECT_NEAR(*deep->front_end.fold_recall_pct, 200.0 / 3.0, 1e-12);
}

// 20 mm forward and 20 mm back (a 40 mm path), the estimate ending 2 mm short of the start:
// end point error 2 mm = 5 % of the path; the true ref_from_last translation is 0, so the
// motion table has no %.
TEST(FrontEnd, EndPointOnAForwardAndBackPath) {
  std::vector<Eigen::Isometry3d> gt_motion, est_motion;
  for (double z : {0.0, 10.0, 20.0, 10.0, 0.0}) {
    gt_motion.push_back(MakeIsometry(Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, z)));
  }
  for (double z : {0.0, 10.0, 20.0, 10.0, 2.0}) {
    est_motion.push_back(MakeIsometry(Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, z)));
  }
  const GroundTruth truth = MakeTruth(gt_motion, kGtRings);
  Reconstruction rec;
  rec.trajectory = Trajectory(est_motion, 1.0);
  rec.metric_scale = true;
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const TrajectoryMetrics& t = report->trajectory;
  EXPECT_NEAR(t.travel_gt_mm, 40.0, 1e-9);
  ASSERT_TRUE(t.end_point_error_mm.has_value());
  EXPECT_NEAR(*t.end_point_error_mm, 2.0, 1e-9);
  ASSERT_TRUE(t.end_point_error_pct.has_value());
  EXPECT_NEAR(*t.end_point_error_pct, 5.0, 1e-9);
  EXPECT_FALSE(report->motion.translation_error_pct.has_value());
  const nlohmann::json j = nlohmann::json::parse(ReportToJson(*report));
  EXPECT_NEAR(j["trajectory"]["end_point_error_pct"].get<double>(), 5.0, 1e-9);
  EXPECT_THAT(FormatPaperTables(*report), HasSubstr("End point (frame 4): error 2.00 mm (5.0 %"));
}

TEST(FrameRecords, ReadFromFramesJsonl) {
  const std::filesystem::path dir =
      std::filesystem::path(::testing::TempDir()) / "haustra_eval_test_frames";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "frames.jsonl").string();
  {
    std::ofstream out(path);
    out << R"({"index":"0","timestamp_s":0,"lumen":{"found":true,"centre_px":{"x":12.5,"y":7}},)"
        << R"("has_pose":true,"timings":[{"stage":"lumen","ms":1.5},{"stage":"total","ms":9.25}]})"
        << "\n\n"
        << R"({"index":"1","timestamp_s":0.2,"lumen":{"found":false},"has_pose":false})" << "\n"
        << R"({"index":"7","reference_index":"5","timestamp_s":0.4,"has_pose":true,"pose_confidence":0.25,)"
        << R"("ref_from_frame":{"m":[1,0,0,1.5, 0,1,0,0, 0,0,1,2, 0,0,0,1]}})" << "\n";
  }
  absl::StatusOr<std::vector<FrameRecord>> records = ReadFramesJsonl(path);
  ASSERT_TRUE(records.ok()) << records.status();
  ASSERT_EQ(records->size(), 3u);
  EXPECT_TRUE((*records)[0].lumen_found);
  EXPECT_EQ((*records)[0].lumen_centre_px, Eigen::Vector2d(12.5, 7.0));
  EXPECT_TRUE((*records)[0].has_pose);
  EXPECT_EQ((*records)[0].total_ms, std::optional<double>(9.25));
  EXPECT_DOUBLE_EQ((*records)[1].timestamp_s, 0.2);
  EXPECT_FALSE((*records)[1].lumen_found);
  EXPECT_FALSE((*records)[1].total_ms.has_value());
  EXPECT_FALSE((*records)[1].ref_from_frame.has_value());
  EXPECT_EQ((*records)[2].index, 7);
  EXPECT_EQ((*records)[2].reference_index, 5);
  EXPECT_DOUBLE_EQ((*records)[2].pose_confidence, 0.25);
  ASSERT_TRUE((*records)[2].ref_from_frame.has_value());
  EXPECT_EQ((*records)[2].ref_from_frame->translation(), Eigen::Vector3d(1.5, 0.0, 2.0));
  {
    std::ofstream out(path, std::ios::app);
    out << R"({"index":"2","lumen":{"found":true}})" << "\n";
  }
  absl::StatusOr<std::vector<FrameRecord>> bad = ReadFramesJsonl(path);
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("line 5: not a frame record"));
  EXPECT_FALSE(ReadFramesJsonl((dir / "missing.jsonl").string()).ok());
}

// A per-frame record with a pose against a reference (client indices = frame numbers).
FrameRecord PoseRecord(int index, int reference, const Eigen::Isometry3d& ref_from_frame,
                       double confidence) {
  FrameRecord r;
  r.timestamp_s = 0.2 * index;
  r.index = index;
  r.reference_index = reference;
  r.has_pose = true;
  r.ref_from_frame = ref_from_frame;
  r.pose_confidence = confidence;
  return r;
}

// Six frames 2 mm apart with a slow yaw, two references (0 and 3). The estimates' rotation
// and direction errors are 0.1, 0.2 deg at frames 1, 2 and 0.3, 0.4 deg at frames 4, 5; the
// references are not scored.
TEST(PoseConfidence, RankCorrelationWithTheRotationAndDirectionErrors) {
  const std::vector<Eigen::Isometry3d> gt = Forward(6, 2.0, 0.5);
  GroundTruth truth = MakeTruth(gt, {});
  truth.folds.reset();
  Reconstruction rec;
  rec.trajectory = Trajectory(gt, 1.0);
  const std::vector<double> error_deg = {0, 0.1, 0.2, 0, 0.3, 0.4};
  const auto records = [&](const std::vector<double>& confidence) {
    std::vector<FrameRecord> out;
    for (int i = 0; i < 6; ++i) {
      const int ref = i < 3 ? 0 : 3;
      // Rotated by the error about x, the translation turned by it about y (it lies in the
      // x-z plane): both errors are error_deg[i].
      const Eigen::Isometry3d ref_from_frame_gt = gt[ref].inverse() * gt[i];
      Eigen::Isometry3d est = ref_from_frame_gt;
      est.linear() = ref_from_frame_gt.linear() * Eigen::AngleAxisd(error_deg[i] * kDeg, Eigen::Vector3d::UnitX());
      est.translation() = Eigen::AngleAxisd(error_deg[i] * kDeg, Eigen::Vector3d::UnitY()) * ref_from_frame_gt.translation();
      out.push_back(PoseRecord(i, ref, est, confidence[i]));
    }
    return out;
  };
  rec.frames = records({1.0, 0.9, 0.8, 0.5, 0.7, 0.6});  // higher for the smaller errors
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const PoseConfidenceMetrics& pc = report->pose_confidence;
  ASSERT_TRUE(pc.available);
  EXPECT_EQ(pc.frames_scored, 4);  // frames 1, 2, 4, 5
  EXPECT_NEAR(*pc.rho_rotation, -1.0, 1e-12);
  EXPECT_EQ(pc.direction_scored, 4);  // each true translation is >= 2 mm
  EXPECT_NEAR(*pc.rho_direction, -1.0, 1e-12);
  EXPECT_NEAR(*pc.confidence_median, 0.75, 1e-12);
  EXPECT_NEAR(*pc.rotation_error_median_confident_deg, 0.15, 1e-9);
  EXPECT_NEAR(*pc.rotation_error_median_doubtful_deg, 0.35, 1e-9);
  rec.frames = records({1.0, 0.1, 0.2, 1.0, 0.3, 0.4});  // higher for the larger errors
  report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_NEAR(*report->pose_confidence.rho_rotation, 1.0, 1e-12);
  // A frame whose reference has no record is not scored.
  rec.frames.erase(rec.frames.begin() + 3);
  report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->pose_confidence.frames_scored, 2);
  EXPECT_FALSE(report->pose_confidence.rho_rotation.has_value());  // fewer than 3
  // Without true poses there is nothing to score.
  truth.world_from_cam.reset();
  rec.trajectory.clear();
  report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_FALSE(report->pose_confidence.available);
}

// The same six frames, the translations of the first reference's frames estimated at half their
// length and the second's at a quarter: segment scales 2 and 4, a drift of 100 % at the switch.
TEST(ReferenceScale, LeastSquaresScalePerReferenceAndItsDrift) {
  const std::vector<Eigen::Isometry3d> gt = Forward(6, 2.0, 0.5);
  GroundTruth truth = MakeTruth(gt, {});
  truth.folds.reset();
  Reconstruction rec;
  rec.trajectory = Trajectory(gt, 1.0);
  for (int i = 0; i < 6; ++i) {
    const int ref = i < 3 ? 0 : 3;
    Eigen::Isometry3d est = gt[ref].inverse() * gt[i];
    est.translation() *= ref == 0 ? 0.5 : 0.25;
    rec.frames.push_back(PoseRecord(i, ref, est, 0.5));
  }
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const ReferenceScaleMetrics& rs = report->reference_scale;
  ASSERT_TRUE(rs.available);
  ASSERT_EQ(rs.segments.size(), 2u);
  EXPECT_EQ(rs.segments[0].reference_index, 0);
  EXPECT_EQ(rs.segments[0].frames, 2);
  EXPECT_NEAR(rs.segments[0].scale, 2.0, 1e-9);
  EXPECT_EQ(rs.segments[1].reference_index, 3);
  EXPECT_NEAR(rs.segments[1].scale, 4.0, 1e-9);
  EXPECT_EQ(rs.switches_scored, 1);
  EXPECT_NEAR(*rs.drift_median_pct, 100.0, 1e-6);
  EXPECT_NEAR(*rs.drift_max_pct, 100.0, 1e-6);
  EXPECT_NEAR(*rs.last_to_first_ratio, 2.0, 1e-9);
  // A scale tied across the switch: no drift.
  for (int i = 3; i < 6; ++i) {
    rec.frames[i].ref_from_frame->translation() *= 2.0;
  }
  report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_NEAR(*report->reference_scale.drift_max_pct, 0.0, 1e-6);
}

// The model over a pass (ModelPassMetrics): five GT folds 50 mm apart passed at 5 mm a frame;
// the model holds fold 0, 2 and 4 once, fold 1 twice (first seen again from frame 8, 1 mm off),
// fold 3 not at all, a ring between two folds that is none of them (24 deg off the axis from
// frame 10; the folds 14 and 34 deg), and a ring whose first frame is unknown.
TEST(ModelPass, CountsFoldsHeldOnceTwiceOrNot) {
  const std::vector<Eigen::Isometry3d> gt = Forward(41, 5.0);
  const std::vector<Points3d> rings = {Circle(20, 30), Circle(20, 80), Circle(20, 130),
                                       Circle(20, 180), Circle(20, 230)};
  const GroundTruth truth = MakeTruth(gt, rings);
  Reconstruction rec;
  rec.trajectory = Trajectory(gt, 1.0);
  Points3d moved = rings[1];
  for (Eigen::Vector3d& p : moved) p.z() += 1.0;
  rec.folds = RecFolds({rings[0], rings[1], moved, rings[2], rings[4], Circle(24.5, 105), rings[3]});
  const std::vector<int64_t> first = {0, 0, 8, 10, 30, 10, -1};
  for (size_t k = 0; k < first.size(); ++k) rec.folds.folds[k].first_frame = first[k];
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const ModelPassMetrics& mp = report->model_pass;
  ASSERT_TRUE(mp.available);
  EXPECT_EQ(mp.gt_seen, 5);
  EXPECT_EQ(mp.held_once, 3);
  EXPECT_EQ(mp.held_more, 1);
  EXPECT_EQ(mp.not_held, 1);
  EXPECT_EQ(mp.rings, 6);
  EXPECT_EQ(mp.rings_unmatched, 1);
  EXPECT_EQ(mp.rings_not_scored, 1);
  // Which ring holds which fold (the rings are labelled 100, 101, ... in order).
  ASSERT_EQ(mp.seen_folds.size(), 5u);
  EXPECT_EQ(mp.seen_folds[0].held_by, std::vector<int>({100}));
  EXPECT_EQ(mp.seen_folds[1].held_by, std::vector<int>({101, 102}));
  EXPECT_EQ(mp.seen_folds[3].held_by, std::vector<int>{});
  ASSERT_EQ(mp.ring_matches.size(), 7u);
  EXPECT_EQ(mp.ring_matches[2].label, 102);
  EXPECT_EQ(mp.ring_matches[2].first_frame, 8);
  EXPECT_EQ(mp.ring_matches[2].gt_id, 1);
  EXPECT_FALSE(mp.ring_matches[5].gt_id.has_value());  // between two folds
  EXPECT_FALSE(mp.ring_matches[6].gt_id.has_value());  // first frame unknown
}

// The travel and the distance from the start that the session reported at its last frame,
// against the truth's: 10 mm forward in 2 mm steps; the session says 11 and 9 mm.
TEST(ReportedTravel, LastRecordAgainstTheTruth) {
  const std::vector<Eigen::Isometry3d> gt = Forward(6, 2.0);
  GroundTruth truth = MakeTruth(gt, {});
  truth.folds.reset();
  Reconstruction rec;
  rec.trajectory = Trajectory(gt, 1.0);
  rec.metric_scale = true;
  for (int i = 0; i < 6; ++i) {
    FrameRecord r = PoseRecord(i, 0, gt[i], 1.0);
    r.travel_distance_mm = i == 5 ? 11.0 : 2.0 * i;
    r.distance_from_start_mm = i == 5 ? 9.0 : 2.0 * i;
    rec.frames.push_back(r);
  }
  absl::StatusOr<EvalReport> report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  const TrajectoryMetrics& t = report->trajectory;
  EXPECT_NEAR(t.travel_gt_mm, 10.0, 1e-9);
  EXPECT_NEAR(*t.reported_travel_mm, 11.0, 1e-9);
  EXPECT_NEAR(*t.reported_travel_error_pct, 10.0, 1e-6);
  EXPECT_NEAR(*t.from_start_gt_mm, 10.0, 1e-9);
  EXPECT_NEAR(*t.reported_from_start_mm, 9.0, 1e-9);
  EXPECT_NEAR(*t.reported_from_start_error_pct, 10.0, 1e-6);
  rec.frames.pop_back();  // no record at the last frame: nothing reported
  report = Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_FALSE(report->trajectory.reported_travel_mm.has_value());
}

TEST(Options, ValidateRejectsImpossibleValues) {
  EXPECT_TRUE(EvalOptions().Validate().ok());
  EvalOptions o;
  o.visible_min_fraction = 1.5;
  EXPECT_FALSE(o.Validate().ok());
  o = EvalOptions();
  o.rpe_gap_frames = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = EvalOptions();
  o.min_paired_azimuths = 1000;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace haustra::eval
