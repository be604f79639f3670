// Tests of the phantom renderer: the truth it writes must agree with the frames it renders.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/common/geometry.h"
#include "core/eval/metrics.h"
#include "core/io/sequence_reader.h"
#include "core/synth/phantom.h"
#include "core/synth/render_sequence.h"
#include "core/synth/trajectory.h"

namespace haustra::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;

Phantom MakePhantom(const PhantomOptions& options) {
  absl::StatusOr<Phantom> p = Phantom::Create(options);
  EXPECT_TRUE(p.ok()) << p.status();
  return *std::move(p);
}

Camera MakeCamera(int w, int h) {
  absl::StatusOr<Camera> c = DefaultCamera(w, h);
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

RenderedFrame RenderOrDie(const Phantom& phantom, const CameraRays& rays,
                          const Eigen::Isometry3d& world_from_cam, uint64_t seed = 0) {
  absl::StatusOr<RenderedFrame> f = phantom.Render(rays, world_from_cam, seed);
  EXPECT_TRUE(f.ok()) << f.status();
  return *std::move(f);
}

CameraRays RaysOrDie(const Camera& camera) {
  absl::StatusOr<CameraRays> r = CameraRays::Create(camera);
  EXPECT_TRUE(r.ok()) << r.status();
  return *std::move(r);
}

Trajectory TrajectoryOrDie(const TrajectoryOptions& o, const Phantom& phantom) {
  absl::StatusOr<Trajectory> t = MakeTrajectory(o, phantom.centreline());
  EXPECT_TRUE(t.ok()) << t.status();
  return *std::move(t);
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * v.size()));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}

// ---------------------------------------------------------------------------------------------
// Options.

TEST(PhantomOptionsTest, DefaultsAreValid) {
  EXPECT_TRUE(PhantomOptions().Validate().ok());
  EXPECT_TRUE(CleanPhantomOptions().Validate().ok());
  EXPECT_TRUE(TrajectoryOptions().Validate().ok());
  EXPECT_TRUE(SynthOptions().Validate().ok());
}

TEST(PhantomOptionsTest, RejectsImpossibleValues) {
  PhantomOptions o;
  o.tube.radius_mm = -1;
  EXPECT_FALSE(Phantom::Create(o).ok());
  o = PhantomOptions();
  o.tube.bend_radius_mm = 30;  // tighter than the tube itself
  EXPECT_FALSE(o.Validate().ok());
  o = PhantomOptions();
  o.shading.gamma = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = PhantomOptions();
  o.folds = {FoldSpec{.s_mm = 40, .height_mm = 20}};  // 80 % of the radius
  EXPECT_FALSE(o.Validate().ok());
  o = PhantomOptions();
  o.folds = {FoldSpec{.s_mm = 40}, FoldSpec{.s_mm = 44}};  // overlapping folds
  EXPECT_FALSE(Phantom::Create(o).ok());
  o = PhantomOptions();
  o.fold_layout.spacing_mm = 8;
  EXPECT_FALSE(o.Validate().ok());
  TrajectoryOptions t;
  t.motion = "5";
  EXPECT_FALSE(t.Validate().ok());
  t = TrajectoryOptions();
  t.num_frames = 1;
  EXPECT_FALSE(t.Validate().ok());
  EXPECT_FALSE(DefaultCamera(0, 320).ok());
}

TEST(PhantomTest, RenderFailsOutsideTheLumen) {
  const Phantom phantom = MakePhantom(CleanPhantomOptions());
  const CameraRays rays = RaysOrDie(MakeCamera(64, 64));
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = Eigen::Vector3d(40, 0, 0);  // beyond the 25 mm wall
  EXPECT_EQ(phantom.Render(rays, pose, 0).status().code(), absl::StatusCode::kFailedPrecondition);
}

// ---------------------------------------------------------------------------------------------
// Geometry and truth.

TEST(CentrelineTest, TubeCoordinatesRoundTrip) {
  for (double bend : {0.0, 400.0}) {
    const Centreline line(bend, 30.0);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> s(-50, 300), xy(-20, 20);
    for (int i = 0; i < 100; ++i) {
      const TubeCoords c{s(rng), xy(rng), xy(rng)};
      const Eigen::Vector3d p = line.FromTube(c);
      const TubeCoords back = line.ToTube(p);
      EXPECT_NEAR(back.s_mm, c.s_mm, 1e-9);
      EXPECT_NEAR(back.x_mm, c.x_mm, 1e-9);
      EXPECT_NEAR(back.y_mm, c.y_mm, 1e-9);
    }
    // The frame at s has z along the tangent (finite difference of the centreline).
    const Eigen::Vector3d tangent = (line.PointAt(100.001) - line.PointAt(99.999)) / 0.002;
    EXPECT_NEAR((line.FrameAt(100).linear().col(2) - tangent).norm(), 0.0, 1e-6);
    EXPECT_NEAR(line.FrameAt(0).translation().norm(), 0.0, 1e-12);
  }
}

TEST(PhantomTest, NormalIsTheFieldGradient) {
  const Phantom phantom = MakePhantom(PhantomOptions());
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> s(20, 200), phi(0, 2 * kPi), rho(10, 25);
  for (int i = 0; i < 200; ++i) {
    const TubeCoords c{s(rng), 0, 0};
    const double a = phi(rng), r = rho(rng);
    const Eigen::Vector3d p = phantom.centreline().FromTube({c.s_mm, r * std::cos(a), r * std::sin(a)});
    Eigen::Vector3d g;
    constexpr double h = 1e-5;
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d e = Eigen::Vector3d::Zero();
      e[k] = h;
      g[k] = (phantom.Field(p + e) - phantom.Field(p - e)) / (2 * h);
    }
    EXPECT_NEAR((phantom.OutwardNormal(p) - g.normalized()).norm(), 0.0, 1e-5) << "at " << p.transpose();
  }
}

TEST(PhantomTest, FoldRingsAreTheInwardMostRidge) {
  const Phantom phantom = MakePhantom(PhantomOptions());
  const io::FoldSet rings = phantom.FoldRings(180);
  ASSERT_GE(rings.folds.size(), 8u);
  ASSERT_EQ(rings.folds.size(), phantom.folds().size());
  const double radius = phantom.options().tube.radius_mm;
  for (size_t k = 0; k < rings.folds.size(); ++k) {
    const FoldRing& fold = rings.folds[k];
    ASSERT_EQ(fold.points_world_mm.size(), 180u);
    ASSERT_GT(fold.circumference_mm, 0.0);  // the phantom stores it
    EXPECT_NEAR(fold.circumference_mm, PolylineLength(fold.points_world_mm, true), 1e-9);
    const FoldSpec& spec = phantom.folds()[k];
    // The ring lies at the fold's mean radius R - h, within the asymmetry and the lobes.
    const double nominal = 2 * kPi * (radius - spec.height_mm);
    EXPECT_NEAR(fold.circumference_mm, nominal, 0.15 * nominal);
    for (const Eigen::Vector3d& p : fold.points_world_mm) {
      EXPECT_NEAR(phantom.Field(p), 0.0, 1e-9);  // on the wall
      const TubeCoords c = phantom.centreline().ToTube(p);
      const double phi = std::atan2(c.y_mm, c.x_mm);
      const double r = phantom.WallRadius(c.s_mm, phi);
      EXPECT_NEAR(r, std::hypot(c.x_mm, c.y_mm), 1e-9);
      EXPECT_NEAR(std::abs(c.s_mm - spec.s_mm), 0.0,
                  spec.half_width_mm + radius * std::tan(spec.tilt_deg * kPi / 180));
      // Inward-most: the wall is further out on either side along the axis.
      for (double ds : {-2.0, -0.3, 0.3, 2.0}) {
        EXPECT_GT(phantom.WallRadius(c.s_mm + ds, phi), r) << "fold " << k << " ds " << ds;
      }
    }
  }
}

TEST(PhantomTest, FoldsAreAtThePapersDepths) {
  const Phantom phantom = MakePhantom(PhantomOptions());
  const Trajectory traj = TrajectoryOrDie(TrajectoryOptions(), phantom);
  const Eigen::Isometry3d cam_from_world = traj.world_from_cam.front().inverse();
  std::vector<double> depths;
  for (const FoldRing& f : phantom.FoldRings().folds) {
    depths.push_back((cam_from_world * ArcLengthCentroid(f.points_world_mm, true)).z());
  }
  ASSERT_FALSE(depths.empty());
  EXPECT_GE(depths.front(), 30.0);
  EXPECT_LE(depths.front(), 40.0);
  EXPECT_GE(std::count_if(depths.begin(), depths.end(),
                          [](double d) { return d >= 30 && d <= 120; }),
            3);
}

// Projected ridge rings fall on the fold edges of the rendered depth map: across the ridge,
// along the direction to the lumen, the depth jumps from the fold to the wall behind it.
TEST(PhantomTest, RidgeRingsFallOnDepthEdges) {
  const Phantom phantom = MakePhantom(CleanPhantomOptions());
  const Camera camera = MakeCamera(320, 320);
  const CameraRays rays = RaysOrDie(camera);
  const Trajectory traj = TrajectoryOrDie(TrajectoryOptions(), phantom);
  const Eigen::Isometry3d cam_from_world = traj.world_from_cam.front().inverse();
  const RenderedFrame frame = RenderOrDie(phantom, rays, traj.world_from_cam.front());
  const cv::Mat& depth = frame.depth_mm;
  auto depth_at = [&](const Eigen::Vector2d& px) {
    const int u = static_cast<int>(std::lround(px.x())), v = static_cast<int>(std::lround(px.y()));
    if (u < 0 || v < 0 || u >= depth.cols || v >= depth.rows) return 0.0;
    return static_cast<double>(depth.at<float>(v, u));
  };
  // Fraction of ring points (visible, not hidden behind a nearer fold) with a depth jump of
  // more than 8 % between neighbouring samples within +-2 px along the direction to the ring's
  // centre. shift_px moves the points outwards first (a control that must fail).
  auto on_edge_fraction = [&](const FoldRing& fold, double shift_px, int* tested) {
    const Eigen::Vector3d centre_cam = cam_from_world * ArcLengthCentroid(fold.points_world_mm, true);
    const auto centre_px = camera.Project(centre_cam);
    int ok = 0, n = 0;
    if (!centre_px) return 0.0;
    for (const Eigen::Vector3d& pw : fold.points_world_mm) {
      const Eigen::Vector3d pc = cam_from_world * pw;
      const auto px = camera.Project(pc);
      if (!px || !camera.IsValidPixel(*px)) continue;
      const Eigen::Vector2d dir = (*centre_px - *px).normalized();
      // Hidden: something much nearer than the ridge around its pixel.
      double nearest = 1e9;
      for (double k = -3; k <= 3; k += 1) {
        const double d = depth_at(*px + k * dir);
        if (d > 0) nearest = std::min(nearest, d);
      }
      if (nearest < 0.9 * pc.norm()) continue;
      ++n;
      const Eigen::Vector2d p0 = *px - shift_px * dir;
      double best = 0.0;
      for (int k = -2; k < 2; ++k) {
        const double a = depth_at(p0 + k * dir), b = depth_at(p0 + (k + 1) * dir);
        if (a > 0 && b > 0) best = std::max(best, std::max(a, b) / std::min(a, b));
        if ((a > 0) != (b > 0)) best = 10.0;
      }
      if (best > 1.08) ++ok;
    }
    *tested = n;
    return n > 0 ? static_cast<double>(ok) / n : 0.0;
  };
  int folds_checked = 0;
  for (const FoldRing& fold : phantom.FoldRings(360).folds) {
    const double z = (cam_from_world * ArcLengthCentroid(fold.points_world_mm, true)).z();
    if (z < 25 || z > 110) continue;
    int tested = 0, tested_control = 0;
    const double fraction = on_edge_fraction(fold, 0.0, &tested);
    if (tested < 90) continue;  // mostly hidden
    ++folds_checked;
    EXPECT_GE(fraction, 0.9) << "fold " << fold.label << " at " << z << " mm, " << tested << " points";
    // Control: the ring moved 5 px outwards misses the edge (only where rings are far apart).
    if (z < 75) {
      EXPECT_LE(on_edge_fraction(fold, 5.0, &tested_control), 0.3) << "fold " << fold.label;
    }
  }
  EXPECT_GE(folds_checked, 3);
}

// The sphere tracer does not skip thin fold tips: its depth matches a brute-force march.
TEST(PhantomTest, DepthMatchesBruteForceMarch) {
  const Phantom phantom = MakePhantom(CleanPhantomOptions());
  const Camera camera = MakeCamera(320, 320);
  const CameraRays rays = RaysOrDie(camera);
  const Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  const RenderedFrame frame = RenderOrDie(phantom, rays, pose);
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> coord(0, 319);
  int checked = 0, mismatched = 0;
  while (checked < 150) {
    const int u = coord(rng), v = coord(rng);
    const auto ray = camera.Unproject(Eigen::Vector2d(u, v));
    if (!ray) continue;
    ++checked;
    constexpr double kStep = 0.05;
    double t = 0.0, hit = 0.0;
    double f_prev = phantom.Field(t * *ray);
    for (t = kStep; t < 600.0; t += kStep) {
      const double f = phantom.Field(t * *ray);
      if (f >= 0) {
        double a = t - kStep, b = t;
        for (int i = 0; i < 50; ++i) {
          const double m = 0.5 * (a + b);
          (phantom.Field(m * *ray) < 0 ? a : b) = m;
        }
        hit = 0.5 * (a + b);
        break;
      }
      f_prev = f;
      if (phantom.centreline().ToTube(t * *ray).s_mm > phantom.options().tube.s_max_mm) break;
    }
    (void)f_prev;
    const double rendered = frame.depth_mm.at<float>(v, u);
    if (std::abs(rendered - hit) > 1e-3 * std::max(1.0, hit)) ++mismatched;
  }
  EXPECT_EQ(mismatched, 0);
}

// One frame's depth, carried into another frame by the true poses, agrees with that frame's.
TEST(PhantomTest, DepthWarpsConsistentlyBetweenFrames) {
  const Phantom phantom = MakePhantom(CleanPhantomOptions());
  const Camera camera = MakeCamera(320, 320);
  const CameraRays rays = RaysOrDie(camera);
  TrajectoryOptions to;
  to.motion = "4";
  const Trajectory traj = TrajectoryOrDie(to, phantom);
  const Eigen::Isometry3d& world_from_a = traj.world_from_cam.front();
  const Eigen::Isometry3d& world_from_b = traj.world_from_cam.back();
  const RenderedFrame a = RenderOrDie(phantom, rays, world_from_a);
  const RenderedFrame b = RenderOrDie(phantom, rays, world_from_b);

  auto errors = [&](const Eigen::Isometry3d& b_from_a) {
    std::vector<double> rel;
    for (int v = 0; v < a.depth_mm.rows; v += 2) {
      for (int u = 0; u < a.depth_mm.cols; u += 2) {
        const float d = a.depth_mm.at<float>(v, u);
        if (d <= 0) continue;
        const auto ray = camera.Unproject(Eigen::Vector2d(u, v));
        const Eigen::Vector3d pb = b_from_a * (d * *ray);
        const auto px = camera.Project(pb);
        if (!px || !camera.IsValidPixel(*px)) continue;
        const int u0 = static_cast<int>(std::floor(px->x())), v0 = static_cast<int>(std::floor(px->y()));
        if (u0 < 0 || v0 < 0 || u0 + 1 >= b.depth_mm.cols || v0 + 1 >= b.depth_mm.rows) continue;
        const double q[4] = {b.depth_mm.at<float>(v0, u0), b.depth_mm.at<float>(v0, u0 + 1),
                             b.depth_mm.at<float>(v0 + 1, u0), b.depth_mm.at<float>(v0 + 1, u0 + 1)};
        const double lo = *std::min_element(q, q + 4), hi = *std::max_element(q, q + 4);
        if (lo <= 0 || hi / lo > 1.03) continue;  // occlusion edge
        const double fx = px->x() - u0, fy = px->y() - v0;
        const double sampled = (1 - fy) * ((1 - fx) * q[0] + fx * q[1]) + fy * ((1 - fx) * q[2] + fx * q[3]);
        rel.push_back(std::abs(sampled - pb.norm()) / pb.norm());
      }
    }
    return rel;
  };
  const std::vector<double> rel = errors(world_from_b.inverse() * world_from_a);
  ASSERT_GT(rel.size(), 5000u);
  EXPECT_LT(Median(rel), 0.01);
  EXPECT_LT(Median(rel), 0.002);  // what bilinear sampling of a smooth depth map gives
  EXPECT_LT(Quantile(rel, 0.9), 0.02);
  // Control: pretending the camera did not move gives errors the test would see.
  EXPECT_GT(Median(errors(Eigen::Isometry3d::Identity())), 0.02);
}

// The photometric model: with noise, texture and specular off, I = C albedo cos / d^2.
class PhotometricTest : public ::testing::TestWithParam<bool> {};

TEST_P(PhotometricTest, IntensityFollowsTheNearLightModel) {
  const bool offset_light = GetParam();
  PhantomOptions o = CleanPhantomOptions();
  o.color = false;
  if (offset_light) o.shading.light_offset_mm = Eigen::Vector3d(3.0, -2.0, 1.0);
  const Phantom phantom = MakePhantom(o);
  const LightCalibration light = phantom.Light();
  ASSERT_TRUE(light.known);
  const Camera camera = MakeCamera(320, 320);
  const CameraRays rays = RaysOrDie(camera);
  const Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  const RenderedFrame f = RenderOrDie(phantom, rays, pose);
  ASSERT_EQ(f.image.type(), CV_8UC1);
  int checked_linear = 0, checked_gray = 0, bad_gray = 0;
  std::vector<double> normal_err_deg;
  for (int v = 1; v + 1 < f.depth_mm.rows; ++v) {
    for (int u = 1; u + 1 < f.depth_mm.cols; ++u) {
      const double d = f.depth_mm.at<float>(v, u);
      if (d <= 0) continue;
      const Eigen::Vector3d ray = *camera.Unproject(Eigen::Vector2d(u, v));
      const Eigen::Vector3d p = d * ray;
      const cv::Vec3f nf = f.normal_cam.at<cv::Vec3f>(v, u);
      const Eigen::Vector3d n(nf[0], nf[1], nf[2]);
      // The normal is the wall's (independently: the field's gradient at the hit point).
      ASSERT_NEAR((n + phantom.OutwardNormal(pose * p)).norm(), 0.0, 1e-4);
      const Eigen::Vector3d to_light = light.light_offset_mm - p;
      const double cos_i = std::max(0.0, n.dot(to_light.normalized()));
      const double expected = light.c * light.albedo * cos_i / to_light.squaredNorm();
      EXPECT_NEAR(f.linear.at<float>(v, u), expected, 1e-5 * expected + 1e-9);
      ++checked_linear;
      // The stored gray, linearised, within its quantisation (+-0.5 level).
      const double g = f.image.at<uint8_t>(v, u);
      if (g > 40 && g < 250) {
        const double linearised = std::pow(g / 255.0, light.gamma);
        const double tol = light.gamma * 0.6 / g;
        ++checked_gray;
        if (std::abs(linearised - expected) > tol * expected) ++bad_gray;
      }
      // Normals agree with the depth map's own shape where the surface is smooth.
      const float dl = f.depth_mm.at<float>(v, u - 1), dr = f.depth_mm.at<float>(v, u + 1);
      const float du = f.depth_mm.at<float>(v - 1, u), dd = f.depth_mm.at<float>(v + 1, u);
      if (std::min({dl, dr, du, dd}) > 0 && std::max({dl, dr, du, dd}) < 1.01 * std::min({dl, dr, du, dd})) {
        // Returns a Vector3d, not the Eigen expression, which would hold a reference to the
        // optional that Unproject returns (gone when the lambda returns).
        auto point = [&](int uu, int vv, float dist) -> Eigen::Vector3d {
          return static_cast<double>(dist) * *camera.Unproject(Eigen::Vector2d(uu, vv));
        };
        const Eigen::Vector3d gx = point(u + 1, v, dr) - point(u - 1, v, dl);
        const Eigen::Vector3d gy = point(u, v + 1, dd) - point(u, v - 1, du);
        Eigen::Vector3d nd = gx.cross(gy).normalized();
        if (nd.dot(ray) > 0) nd = -nd;
        normal_err_deg.push_back(std::acos(std::clamp(nd.dot(n), -1.0, 1.0)) * 180 / kPi);
      }
    }
  }
  EXPECT_GT(checked_linear, 50000);
  EXPECT_GT(checked_gray, 10000);
  EXPECT_LE(bad_gray, checked_gray / 1000);
  EXPECT_LT(Median(normal_err_deg), 2.0);
}

INSTANTIATE_TEST_SUITE_P(LightAtLensAndOffset, PhotometricTest, ::testing::Bool());

// A colour frame converted to gray (cv::cvtColor) inverts with the same calibration.
TEST(PhantomTest, ColourFramesInvertThroughGrayConversion) {
  const Phantom phantom = MakePhantom(CleanPhantomOptions());
  const LightCalibration light = phantom.Light();
  const Camera camera = MakeCamera(160, 160);
  const CameraRays rays = RaysOrDie(camera);
  const RenderedFrame f = RenderOrDie(phantom, rays, Eigen::Isometry3d::Identity());
  ASSERT_EQ(f.image.type(), CV_8UC3);
  cv::Mat gray;
  cv::cvtColor(f.image, gray, cv::COLOR_BGR2GRAY);
  std::vector<double> rel;
  for (int v = 0; v < gray.rows; ++v) {
    for (int u = 0; u < gray.cols; ++u) {
      const double d = f.depth_mm.at<float>(v, u);
      const double g = gray.at<uint8_t>(v, u);
      if (d <= 0 || g < 40 || g > 250) continue;
      const Eigen::Vector3d ray = *camera.Unproject(Eigen::Vector2d(u, v));
      const cv::Vec3f nf = f.normal_cam.at<cv::Vec3f>(v, u);
      const double cos_i = -Eigen::Vector3d(nf[0], nf[1], nf[2]).dot(ray);
      // The distance the near-light model gives back: d = sqrt(C albedo cos / I).
      const double d_est = std::sqrt(light.c * light.albedo * cos_i / std::pow(g / 255.0, light.gamma));
      rel.push_back(std::abs(d_est - d) / d);
    }
  }
  ASSERT_GT(rel.size(), 5000u);
  EXPECT_LT(Median(rel), 0.005);
  EXPECT_LT(Quantile(rel, 0.99), 0.02);
}

// Exposure: tissue at 20 mm facing the light is bright but not clipped; the lumen is the dark
// centre, around the far centreline.
TEST(PhantomTest, ExposureLeavesTheLumenDark) {
  const PhantomOptions options;
  const Phantom phantom = MakePhantom(options);
  const LightCalibration light = phantom.Light();
  EXPECT_LT(light.c * options.shading.albedo_bgr.maxCoeff() / (20.0 * 20.0), 0.97);
  EXPECT_GT(std::pow(light.c * light.albedo / (20.0 * 20.0), 1.0 / light.gamma), 0.6);
  const Camera camera = MakeCamera(320, 320);
  const CameraRays rays = RaysOrDie(camera);
  const Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  const RenderedFrame f = RenderOrDie(phantom, rays, pose);
  cv::Mat gray, blurred;
  cv::cvtColor(f.image, gray, cv::COLOR_BGR2GRAY);
  cv::GaussianBlur(gray, blurred, cv::Size(0, 0), 4.0);
  double near_sum = 0, far_sum = 0;
  int near_n = 0, far_n = 0;
  for (int v = 0; v < gray.rows; ++v) {
    for (int u = 0; u < gray.cols; ++u) {
      const float d = f.depth_mm.at<float>(v, u);
      if (d > 0 && d < 30) near_sum += gray.at<uint8_t>(v, u), ++near_n;
      if (d > 150) far_sum += gray.at<uint8_t>(v, u), ++far_n;
    }
  }
  ASSERT_GT(near_n, 1000);
  ASSERT_GT(far_n, 50);
  EXPECT_LT(far_sum / far_n, 0.3 * near_sum / near_n);
  // The darkest spot of the blurred valid image lies near the far centreline.
  const cv::Mat valid = camera.ValidMask();
  cv::Mat eroded;
  cv::erode(valid, eroded, cv::Mat(), cv::Point(-1, -1), 10);
  cv::Point darkest;
  cv::minMaxLoc(blurred, nullptr, nullptr, &darkest, nullptr, eroded);
  const auto far_axis = camera.Project(pose.inverse() * phantom.centreline().PointAt(150.0));
  ASSERT_TRUE(far_axis.has_value());
  EXPECT_LT((Eigen::Vector2d(darkest.x, darkest.y) - *far_axis).norm(), 30.0)
      << "darkest at " << darkest << ", far axis at " << far_axis->transpose();
}

// ---------------------------------------------------------------------------------------------
// Determinism.

TEST(PhantomTest, DeterministicForASeed) {
  const Phantom phantom = MakePhantom(PhantomOptions());
  const CameraRays rays = RaysOrDie(MakeCamera(96, 96));
  const Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  const RenderedFrame a = RenderOrDie(phantom, rays, pose, 5);
  const RenderedFrame b = RenderOrDie(phantom, rays, pose, 5);
  const RenderedFrame c = RenderOrDie(phantom, rays, pose, 6);
  EXPECT_EQ(cv::norm(a.image, b.image, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.depth_mm, b.depth_mm, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a.image, c.image, cv::NORM_L1), 0.0);      // other noise
  EXPECT_EQ(cv::norm(a.depth_mm, c.depth_mm, cv::NORM_INF), 0.0);  // same scene

  PhantomOptions parallel_options;
  parallel_options.parallel = true;
  const RenderedFrame p = RenderOrDie(MakePhantom(parallel_options), rays, pose, 5);
  EXPECT_EQ(cv::norm(a.image, p.image, cv::NORM_INF), 0.0);

  PhantomOptions other_seed;
  other_seed.seed = 2;
  const Phantom other = MakePhantom(other_seed);
  EXPECT_NE(other.folds()[0].height_mm, phantom.folds()[0].height_mm);
  // A fresh phantom with the same options renders the same bytes.
  const RenderedFrame again = RenderOrDie(MakePhantom(PhantomOptions()), rays, pose, 5);
  EXPECT_EQ(cv::norm(a.image, again.image, cv::NORM_INF), 0.0);
}

TEST(PhantomTest, NoiseHasTheConfiguredSpread) {
  PhantomOptions o = CleanPhantomOptions();
  o.color = false;
  o.noise.read_sigma_gray = 3.0;
  const Phantom phantom = MakePhantom(o);
  const CameraRays rays = RaysOrDie(MakeCamera(160, 160));
  const Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  const RenderedFrame a = RenderOrDie(phantom, rays, pose, 1);
  const RenderedFrame b = RenderOrDie(phantom, rays, pose, 2);
  cv::Mat diff;
  cv::subtract(a.image, b.image, diff, cv::noArray(), CV_32F);
  cv::Scalar mean, sd;
  cv::meanStdDev(diff, mean, sd, a.depth_mm > 0);
  // Two independent draws: the difference has sigma sqrt(2) * 3 (plus rounding, 1/sqrt(6)).
  EXPECT_NEAR(sd[0], std::sqrt(2.0 * 9.0 + 1.0 / 6.0), 0.3);
  EXPECT_NEAR(mean[0], 0.0, 0.1);
}

// ---------------------------------------------------------------------------------------------
// Trajectories.

TEST(TrajectoryTest, PaperMotionsReachTheirTotals) {
  const Phantom phantom = MakePhantom(CleanPhantomOptions());
  struct Case {
    std::string motion;
    Eigen::Vector3d rotation_deg, translation_mm;
  };
  const std::vector<Case> cases = {{"1", {0, 2, 0}, {0, 0, 5}},
                                   {"2", {2, 0, 0}, {0, 0, 10}},
                                   {"3", {1, 2, 0}, {0, 0, 5}},
                                   {"4", {2, 1, 0}, {0, 0, 10}},
                                   {"custom", {0.5, -1, 3}, {1, -2, 7}}};
  for (const Case& c : cases) {
    TrajectoryOptions o;
    o.motion = c.motion;
    o.rotation_deg = c.rotation_deg;
    o.translation_mm = c.translation_mm;
    o.start_offset_mm = {2.0, -1.0};
    const Trajectory t = TrajectoryOrDie(o, phantom);
    ASSERT_EQ(t.world_from_cam.size(), 50u);
    const Eigen::Isometry3d cam0_from_last = t.world_from_cam.front().inverse() * t.world_from_cam.back();
    EXPECT_NEAR((RotationVector(cam0_from_last.linear()) * 180 / kPi - c.rotation_deg).norm(), 0, 1e-9)
        << c.motion;
    EXPECT_NEAR((cam0_from_last.translation() - c.translation_mm).norm(), 0, 1e-9) << c.motion;
    // Linear in between.
    const Eigen::Isometry3d cam0_from_mid = t.world_from_cam.front().inverse() * t.world_from_cam[49 / 2 + 0];
    const double u = 24.0 / 49.0;
    EXPECT_NEAR((cam0_from_mid.translation() - u * c.translation_mm).norm(), 0, 1e-9);
    EXPECT_NEAR(t.timestamps_s[10], 10 / o.fps, 1e-12);
    // Starts looking down the axis, offset from it.
    EXPECT_NEAR((t.world_from_cam.front().translation() - Eigen::Vector3d(2, -1, 0)).norm(), 0, 1e-12);
  }
}

TEST(TrajectoryTest, LongPassStaysInTheLumenAndComesBack) {
  const Phantom phantom = MakePhantom(PhantomOptions());
  TrajectoryOptions o;
  o.motion = "long";
  const Trajectory t = TrajectoryOrDie(o, phantom);
  ASSERT_EQ(t.world_from_cam.size(), 200u);
  double max_s = 0, max_step = 0;
  for (size_t i = 0; i < t.world_from_cam.size(); ++i) {
    const Eigen::Vector3d p = t.world_from_cam[i].translation();
    EXPECT_LT(phantom.Field(p), -5.0) << "frame " << i;  // well inside the wall
    max_s = std::max(max_s, phantom.centreline().ToTube(p).s_mm);
    if (i > 0) max_step = std::max(max_step, (p - t.world_from_cam[i - 1].translation()).norm());
  }
  EXPECT_NEAR(max_s, o.long_distance_mm, 2.0);
  EXPECT_LT(max_step, 2 * kPi * o.long_distance_mm / 2 / 199 + 1.0);  // smooth, no jumps
  EXPECT_LT((t.world_from_cam.back().translation() - t.world_from_cam.front().translation()).norm(),
            3.0 * o.tremor_translation_mm);
}

// ---------------------------------------------------------------------------------------------
// Sequence folder.

// The renderer's truth handed to the evaluation in memory, with no sequence folder: the true
// motion and rings, as a metric reconstruction, score zero error on every visible fold.
TEST(SequenceTest, TruthInMemoryScoresWithoutAFolder) {
  const Phantom phantom = MakePhantom(PhantomOptions());
  TrajectoryOptions t;
  t.motion = "2";
  t.num_frames = 5;
  const Trajectory traj = TrajectoryOrDie(t, phantom);
  eval::GroundTruth truth;
  truth.name = "phantom";
  truth.source = "phantom";
  truth.camera = MakeCamera(320, 320);
  truth.frame_timestamps_s = traj.timestamps_s;
  truth.world_from_cam = traj.world_from_cam;
  truth.folds = phantom.FoldRings(180);
  eval::Reconstruction rec;
  rec.metric_scale = true;
  const Eigen::Isometry3d ref_from_world = traj.world_from_cam.front().inverse();
  for (size_t i = 0; i < traj.world_from_cam.size(); ++i) {
    rec.trajectory.push_back({traj.timestamps_s[i], ref_from_world * traj.world_from_cam[i]});
  }
  rec.folds.folds = eval::RingsInCamera(truth.folds->folds, ref_from_world);
  absl::StatusOr<eval::EvalReport> report = eval::Evaluate(truth, rec);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->trajectory.frames_reconstructed, 5);
  EXPECT_GE(report->folds.visible, 2);
  EXPECT_EQ(report->folds.failures, 0);
  EXPECT_EQ(report->folds.scored_depth, report->folds.matched);
  EXPECT_NEAR(report->folds.depth_mad_mm, 0.0, 1e-9);
  EXPECT_NEAR(report->folds.circumference_mad_mm, 0.0, 1e-9);
  ASSERT_TRUE(report->motion.available);
  EXPECT_GT(report->motion.translation_gt_mm, 1.0);
  EXPECT_NEAR(report->motion.translation_error_mm, 0.0, 1e-9);
  ASSERT_TRUE(report->trajectory.ate_se3.has_value());
  EXPECT_NEAR(report->trajectory.ate_se3->rmse_mm, 0.0, 1e-9);
}

TEST(SequenceTest, WrittenSequenceRoundTrips) {
  const std::string dir =
      (std::filesystem::path(::testing::TempDir()) / "synth_round_trip").string();
  std::filesystem::remove_all(dir);
  SynthOptions o;
  o.width_px = 128;
  o.height_px = 96;
  o.trajectory.num_frames = 3;
  o.trajectory.motion = "2";
  o.ring_points = 180;
  absl::StatusOr<SynthSummary> summary = RenderSequence(o, dir);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_EQ(summary->frames, 3);
  EXPECT_GE(summary->folds_in_view, 3);

  absl::StatusOr<io::Sequence> seq = io::ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  ASSERT_EQ(seq->frames.size(), 3u);
  const Camera camera = MakeCamera(128, 96);
  EXPECT_EQ(seq->camera.width_px(), 128);
  EXPECT_EQ(seq->camera.height_px(), 96);
  EXPECT_NEAR(seq->camera.fx_px(), camera.fx_px(), 1e-6);
  ASSERT_TRUE(seq->light.has_value());
  const Phantom phantom = MakePhantom(o.phantom);
  EXPECT_NEAR(seq->light->c, phantom.Light().c, 1e-9);
  EXPECT_NEAR(seq->light->gamma, phantom.Light().gamma, 1e-9);
  EXPECT_NEAR(seq->light->albedo, phantom.Light().albedo, 1e-9);
  const Trajectory traj = TrajectoryOrDie(o.trajectory, phantom);
  ASSERT_TRUE(seq->gt_poses.has_value());
  ASSERT_EQ(seq->gt_poses->size(), 3u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(((*seq->gt_poses)[i].world_from_cam.matrix() - traj.world_from_cam[i].matrix()).norm(), 0, 1e-6);
  }
  ASSERT_TRUE(seq->gt_folds.has_value());
  const io::FoldSet rings = phantom.FoldRings(180);
  ASSERT_EQ(seq->gt_folds->folds.size(), rings.folds.size());
  EXPECT_NEAR(seq->gt_folds->folds[0].circumference_mm, rings.folds[0].circumference_mm, 1e-3);
  EXPECT_NEAR((seq->gt_folds->folds[0].points_world_mm[7] - rings.folds[0].points_world_mm[7]).norm(), 0, 1e-3);

  const CameraRays rays = RaysOrDie(camera);
  const RenderedFrame expected = RenderOrDie(phantom, rays, traj.world_from_cam[2], 2);
  absl::StatusOr<cv::Mat> image = io::ReadFrame(*seq, 2);
  ASSERT_TRUE(image.ok()) << image.status();
  EXPECT_EQ(cv::norm(*image, expected.image, cv::NORM_INF), 0.0);  // PNG is lossless
  ASSERT_TRUE(seq->has_gt_depth);
  absl::StatusOr<cv::Mat> depth = io::ReadGtDepth(*seq, 2);
  ASSERT_TRUE(depth.ok()) << depth.status();
  EXPECT_LE(cv::norm(*depth, expected.depth_mm, cv::NORM_INF), 0.0051);  // 1/100 mm steps
  std::filesystem::remove_all(dir);
}

// gt/lumen.csv of a straight forward motion: every frame has the lumen in view, inside the
// image; on a straight tube with the camera on its axis it is the principal point.
TEST(SequenceTest, ForwardMotionGetsALumenTruthInsideTheImage) {
  for (double bend_radius_mm : {500.0, 0.0}) {
    const std::string dir = (std::filesystem::path(::testing::TempDir()) /
                             ("synth_lumen_" + std::to_string(static_cast<int>(bend_radius_mm))))
                                .string();
    std::filesystem::remove_all(dir);
    SynthOptions o;
    o.width_px = 96;
    o.height_px = 80;
    o.trajectory.motion = "custom";
    o.trajectory.translation_mm = Eigen::Vector3d(0, 0, 12);
    o.trajectory.num_frames = 4;
    o.phantom.tube.bend_radius_mm = bend_radius_mm;
    o.write_depth = false;
    ASSERT_TRUE(RenderSequence(o, dir).ok());
    absl::StatusOr<io::Sequence> seq = io::ReadSequence(dir);
    ASSERT_TRUE(seq.ok()) << seq.status();
    ASSERT_TRUE(seq->gt_lumen.has_value());
    ASSERT_EQ(seq->gt_lumen->size(), 4u);
    for (int i = 0; i < 4; ++i) {
      const io::LumenTruth& t = (*seq->gt_lumen)[i];
      SCOPED_TRACE(testing::Message() << "bend " << bend_radius_mm << " frame " << i);
      EXPECT_EQ(t.index, i);
      EXPECT_TRUE(t.in_view);
      EXPECT_NEAR(t.ahead_mm, 150.0, 0.05);
      EXPECT_GE(t.centre_px.x(), 0.0);
      EXPECT_LE(t.centre_px.x(), o.width_px - 1.0);
      EXPECT_GE(t.centre_px.y(), 0.0);
      EXPECT_LE(t.centre_px.y(), o.height_px - 1.0);
      if (bend_radius_mm == 0.0) {  // 2 decimals in the file
        EXPECT_NEAR(t.centre_px.x(), seq->camera.cx_px(), 0.005);
        EXPECT_NEAR(t.centre_px.y(), seq->camera.cy_px(), 0.005);
      }
    }
    std::filesystem::remove_all(dir);
  }
}

// The lumen truth's two limits: the tube's end clips ahead_mm, and a camera looking back down
// the tube does not see the point ahead.
TEST(SequenceTest, LumenTruthClipsAtTheTubeEndAndIsOutOfViewBehind) {
  const Centreline straight(0.0, 0.0);
  const Camera camera = MakeCamera(96, 80);
  const Eigen::Isometry3d near_end =
      MakeIsometry(Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, 400));
  const io::LumenTruth clipped = LumenTruthOf(straight, 500.0, camera, near_end, 3);
  EXPECT_EQ(clipped.index, 3);
  EXPECT_NEAR(clipped.ahead_mm, 100.0, 1e-9);
  EXPECT_TRUE(clipped.in_view);
  const Eigen::Isometry3d backwards =
      MakeIsometry(Eigen::Vector3d(0, kPi, 0), Eigen::Vector3d(0, 0, 100));
  const io::LumenTruth behind = LumenTruthOf(straight, 500.0, camera, backwards, 0);
  EXPECT_FALSE(behind.in_view);
  EXPECT_NEAR(behind.ahead_mm, 150.0, 1e-9);
}

TEST(SequenceTest, JpegFramesAreWrittenAsJpeg) {
  const std::string dir = (std::filesystem::path(::testing::TempDir()) / "synth_jpeg").string();
  std::filesystem::remove_all(dir);
  SynthOptions o;
  o.width_px = 64;
  o.height_px = 64;
  o.trajectory.num_frames = 2;
  o.writer.frame_extension = ".jpg";
  o.writer.jpeg_quality = 80;
  ASSERT_TRUE(RenderSequence(o, dir).ok());
  absl::StatusOr<io::Sequence> seq = io::ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  ASSERT_EQ(seq->frames.size(), 2u);
  EXPECT_THAT(seq->frames[0].file, ::testing::EndsWith(".jpg"));
  std::filesystem::remove_all(dir);
}

TEST(JpegTest, RoundTripChangesTheImageALittle) {
  const Phantom phantom = MakePhantom(PhantomOptions());
  const RenderedFrame f = RenderOrDie(phantom, RaysOrDie(MakeCamera(96, 96)), Eigen::Isometry3d::Identity());
  const cv::Mat j = JpegRoundTrip(f.image, 75);
  ASSERT_EQ(j.size(), f.image.size());
  ASSERT_EQ(j.type(), f.image.type());
  const double mean_abs = cv::norm(j, f.image, cv::NORM_L1) / (j.total() * j.channels());
  EXPECT_GT(mean_abs, 0.1);
  EXPECT_LT(mean_abs, 6.0);
}

}  // namespace
}  // namespace haustra::synth
