#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "core/calib/calibrate.h"
#include "core/common/camera.h"
#include "core/io/camera_yaml.h"

namespace haustra::calib {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

std::string DataDir(const std::string& sub) {
  return (fs::path(HAUSTRA_SHARED_DATA_DIR) / "calibration" / sub).string();
}

std::string FreshDir(const std::string& name) {
  const fs::path dir = fs::path(::testing::TempDir()) / "haustra_calib_test" / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// The board corners of one used view, moved into the camera with the view's rvec / tvec and
// projected by our Camera, against cv::fisheye::projectPoints / cv::projectPoints.
void ExpectProjectionAgreesWithOpenCv(const CalibrationResult& r, const CalibrationOptions& o) {
  const std::vector<cv::Point3f> board =
      BoardPoints(o.detection.board_cols, o.detection.board_rows, o.square_mm);
  const Camera& cam = r.camera;
  const cv::Mat K(cam.K());
  int checked = 0;
  for (const ViewResult& v : r.views) {
    if (!v.used) continue;
    std::vector<cv::Point2d> cv_px;
    if (cam.model() == CameraModel::kKannalaBrandt) {
      const std::vector<cv::Point3d> obj(board.begin(), board.end());
      cv::fisheye::projectPoints(obj, cv_px, v.rvec, v.tvec_mm, K, cam.distortion());
    } else {
      const std::vector<cv::Point3d> obj(board.begin(), board.end());
      cv::projectPoints(obj, v.rvec, v.tvec_mm, K, cam.distortion(), cv_px);
    }
    cv::Matx33d R;
    cv::Rodrigues(v.rvec, R);
    double sum_sq_observed = 0.0;
    for (size_t j = 0; j < board.size(); ++j) {
      const cv::Vec3d p = R * cv::Vec3d(board[j].x, board[j].y, board[j].z) + v.tvec_mm;
      const std::optional<Eigen::Vector2d> px = cam.Project(Eigen::Vector3d(p[0], p[1], p[2]));
      ASSERT_TRUE(px.has_value()) << v.name << " corner " << j;
      EXPECT_NEAR(px->x(), cv_px[j].x, 1e-6) << v.name << " corner " << j;
      EXPECT_NEAR(px->y(), cv_px[j].y, 1e-6) << v.name << " corner " << j;
      sum_sq_observed +=
          (*px - Eigen::Vector2d(v.corners_px[j].x, v.corners_px[j].y)).squaredNorm();
    }
    // Our projection reproduces the view's reported RMS.
    EXPECT_NEAR(std::sqrt(sum_sq_observed / board.size()), v.rms_px, 1e-6) << v.name;
    ++checked;
  }
  EXPECT_EQ(checked, r.views_used);
}

void ExpectRoundTripsThroughCameraYaml(const Camera& cam, const std::string& name) {
  const std::string path = (fs::path(FreshDir(name)) / "camera.yaml").string();
  ASSERT_TRUE(io::WriteCameraYaml(path, cam).ok());
  const absl::StatusOr<Camera> back = io::ReadCameraYaml(path);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->model(), cam.model());
  EXPECT_EQ(back->width_px(), cam.width_px());
  EXPECT_EQ(back->height_px(), cam.height_px());
  EXPECT_DOUBLE_EQ(back->fx_px(), cam.fx_px());
  EXPECT_DOUBLE_EQ(back->fy_px(), cam.fy_px());
  EXPECT_DOUBLE_EQ(back->cx_px(), cam.cx_px());
  EXPECT_DOUBLE_EQ(back->cy_px(), cam.cy_px());
  ASSERT_EQ(back->distortion().size(), cam.distortion().size());
  for (size_t i = 0; i < cam.distortion().size(); ++i) {
    EXPECT_DOUBLE_EQ(back->distortion()[i], cam.distortion()[i]) << "D[" << i << "]";
  }
  EXPECT_EQ(back->has_explicit_fov(), cam.has_explicit_fov());
  if (cam.has_explicit_fov()) {
    EXPECT_NEAR(back->fov_deg(), cam.fov_deg(), 1e-9);
  }
  // Same rays: a pixel near the edge of the calibrated region unprojects identically.
  const Eigen::Vector2d px(cam.cx_px() + 0.3 * cam.width_px(), cam.cy_px() - 0.2 * cam.height_px());
  const auto a = cam.Unproject(px), b = back->Unproject(px);
  ASSERT_TRUE(a && b);
  EXPECT_LT((*a - *b).norm(), 1e-12);
}

// ---------------------------------------------------------------------------------------------
// Options and helpers.

TEST(CalibrationOptions, DefaultsValidateAndImpossibleValuesAreRejected) {
  EXPECT_TRUE(CalibrationOptions().Validate().ok());
  EXPECT_TRUE(DetectionOptions().Validate().ok());
  CalibrationOptions o;
  o.square_mm = 0.0;
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("square_mm"));
  o = CalibrationOptions();
  o.detection.board_cols = 1;
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("2 x 2"));
  o = CalibrationOptions();
  o.min_views = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = CalibrationOptions();
  o.fov_deg = -1.0;
  EXPECT_FALSE(o.Validate().ok());
  DetectionOptions d;
  d.use_sector_detector = d.use_classic_detector = false;
  EXPECT_FALSE(d.Validate().ok());
  d = DetectionOptions();
  d.upscale_below_px = 2000;
  EXPECT_FALSE(d.Validate().ok());
}

TEST(BoardPoints, RowMajorGridInMillimetres) {
  const std::vector<cv::Point3f> p = BoardPoints(7, 6, 2.0);
  ASSERT_EQ(p.size(), 42u);
  EXPECT_EQ(p[0], cv::Point3f(0, 0, 0));
  EXPECT_EQ(p[1], cv::Point3f(2, 0, 0));
  EXPECT_EQ(p[7], cv::Point3f(0, 2, 0));
  EXPECT_EQ(p[41], cv::Point3f(12, 10, 0));
}

TEST(ReadCalibrationImages, MissingPathIsAnErrorNamingIt) {
  const auto r = ReadCalibrationImages("/nonexistent/haustra/*.png");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("/nonexistent/haustra"));
}

TEST(DetectBoardCorners, BlankImageIsNotFound) {
  const cv::Mat blank(240, 320, CV_8UC1, cv::Scalar(128));
  const auto r = DetectBoardCorners(DetectionOptions(), blank);
  EXPECT_TRUE(absl::IsNotFound(r.status())) << r.status();
  EXPECT_TRUE(absl::IsInvalidArgument(DetectBoardCorners(DetectionOptions(), cv::Mat()).status()));
}

// ---------------------------------------------------------------------------------------------
// Synthetic: board corners rendered through a known camera.

struct SyntheticSet {
  std::vector<ViewInput> views;
  std::vector<cv::Vec3d> rvecs, tvecs;
};

// Poses of a cols x rows board (square_mm) spread over the field of view: the board's centre
// at off-axis angles up to max_angle_deg, tilted up to 45 degrees, every corner inside the
// image. Exact projections plus Gaussian noise of sigma_px.
SyntheticSet RenderBoards(const Camera& cam, const CalibrationOptions& o, int num_views,
                          double max_angle_deg, double sigma_px, uint32_t seed) {
  const std::vector<cv::Point3f> board =
      BoardPoints(o.detection.board_cols, o.detection.board_rows, o.square_mm);
  const Eigen::Vector3d centre((o.detection.board_cols - 1) * o.square_mm / 2.0,
                               (o.detection.board_rows - 1) * o.square_mm / 2.0, 0.0);
  const double extent_mm = (o.detection.board_cols - 1) * o.square_mm;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, sigma_px);
  SyntheticSet set;
  int attempts = 0;
  while (static_cast<int>(set.views.size()) < num_views && ++attempts < 100000) {
    // Off-axis angle spread evenly over views (area-uniform), random azimuth.
    const double alpha = max_angle_deg * kPi / 180.0 * std::sqrt(u01(rng));
    const double phi = 2.0 * kPi * u01(rng);
    const double dist = extent_mm * (0.9 + 1.2 * u01(rng));
    const Eigen::Vector3d dir(std::sin(alpha) * std::cos(phi), std::sin(alpha) * std::sin(phi),
                              std::cos(alpha));
    const Eigen::Matrix3d R =
        (Eigen::AngleAxisd(2.0 * kPi * u01(rng), Eigen::Vector3d::UnitZ()) *
         Eigen::AngleAxisd((u01(rng) - 0.5) * kPi / 2.0, Eigen::Vector3d::UnitX()) *
         Eigen::AngleAxisd((u01(rng) - 0.5) * kPi / 2.0, Eigen::Vector3d::UnitY()))
            .toRotationMatrix();
    const Eigen::Vector3d t = dist * dir - R * centre;
    ViewInput v;
    v.name = "synthetic_" + std::to_string(set.views.size());
    bool ok = true;
    for (const cv::Point3f& b : board) {
      const Eigen::Vector3d p = R * Eigen::Vector3d(b.x, b.y, b.z) + t;
      const auto px = cam.Project(p);
      if (!px || px->x() < 2 || px->y() < 2 || px->x() > cam.width_px() - 3 ||
          px->y() > cam.height_px() - 3) {
        ok = false;
        break;
      }
      v.corners_px.emplace_back(static_cast<float>(px->x() + noise(rng)),
                                static_cast<float>(px->y() + noise(rng)));
    }
    // The board must face the camera (tilt < 75 degrees from the viewing ray).
    const Eigen::Vector3d normal = R.col(2);
    if (!ok || std::abs(normal.dot(dir)) < std::cos(75.0 * kPi / 180.0)) continue;
    cv::Mat Rcv;
    cv::eigen2cv(Eigen::Matrix3d(R), Rcv);
    cv::Vec3d rvec;
    cv::Rodrigues(Rcv, rvec);
    set.views.push_back(std::move(v));
    set.rvecs.push_back(rvec);
    set.tvecs.emplace_back(t.x(), t.y(), t.z());
  }
  return set;
}

// A MiroCam-like capsule camera (320 x 320, about 160 degrees).
Camera TrueCapsuleCamera() {
  return *Camera::Create(CameraModel::kKannalaBrandt, 320, 320, 139.6, 138.9, 161.4, 158.7,
                         {-0.06, 0.21, -0.19, 0.05});
}

TEST(CalibrateFromCorners, RecoversAKnownKannalaBrandtCamera) {
  const Camera truth = TrueCapsuleCamera();
  CalibrationOptions o;  // 7 x 6, 2 mm, kannala_brandt
  const SyntheticSet set = RenderBoards(truth, o, 16, 65.0, 0.05, 7);
  ASSERT_EQ(set.views.size(), 16u);
  const absl::StatusOr<CalibrationResult> r = CalibrateFromCorners(o, {320, 320}, set.views);
  ASSERT_TRUE(r.ok()) << r.status();
  std::printf("synthetic KB: %s", r->Report().c_str());
  EXPECT_EQ(r->views_used, 16);
  // RMS of Gaussian noise with sigma 0.05 px per axis: 0.05 sqrt(2) = 0.071 px, a little less
  // after the fit absorbs some of it.
  EXPECT_GT(r->rms_px, 0.04);
  EXPECT_LT(r->rms_px, 0.09);
  const Camera& c = r->camera;
  EXPECT_NEAR(c.fx_px(), truth.fx_px(), 0.15);
  EXPECT_NEAR(c.fy_px(), truth.fy_px(), 0.15);
  EXPECT_NEAR(c.cx_px(), truth.cx_px(), 0.1);
  EXPECT_NEAR(c.cy_px(), truth.cy_px(), 0.1);
  const double k_tol[4] = {0.005, 0.02, 0.03, 0.02};
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR(c.distortion()[i], truth.distortion()[i], k_tol[i]) << "k" << i + 1;
  }
  // The poses too (the board's translation, mm).
  for (size_t v = 0; v < set.views.size(); ++v) {
    EXPECT_LT(cv::norm(r->views[v].tvec_mm - set.tvecs[v]), 0.05) << v;
    EXPECT_LT(cv::norm(r->views[v].rvec - set.rvecs[v]), 5e-3) << v;  // 0.3 deg
  }
  // What matters for reconstruction: rays. Every pixel within 70 degrees unprojects to the
  // true ray within 0.05 degrees.
  double worst_deg = 0.0;
  for (int y = 0; y < 320; y += 8) {
    for (int x = 0; x < 320; x += 8) {
      const auto t = truth.Unproject({x, y});
      if (!t || Camera::RayAngle(*t) > 70.0 * kPi / 180.0) continue;
      const auto e = c.Unproject({x, y});
      ASSERT_TRUE(e.has_value());
      worst_deg = std::max(worst_deg, std::acos(std::min(1.0, t->dot(*e))) * 180.0 / kPi);
    }
  }
  EXPECT_LT(worst_deg, 0.05);
  ExpectProjectionAgreesWithOpenCv(*r, o);
  ExpectRoundTripsThroughCameraYaml(c, "synthetic_kb");
  // Field of view: the detected corners reach about 2 x (65 + half a board) degrees.
  EXPECT_GT(r->fov_observed_deg, 130.0);
  EXPECT_LE(r->fov_observed_deg, r->fov_diagonal_deg + 1e-9);
}

TEST(CalibrateFromCorners, DropsTheViewsTheSolverNamesAndSaysWhich) {
  const Camera truth = TrueCapsuleCamera();
  CalibrationOptions o;
  o.check_conditioning = true;  // CALIB_CHECK_COND: the solver throws and names the view
  SyntheticSet set = RenderBoards(truth, o, 10, 65.0, 0.05, 11);
  ASSERT_EQ(set.views.size(), 10u);
  // A board 3 m away: its 42 corners fall within a pixel.
  ViewInput far;
  far.name = "far_away";
  for (const cv::Point3f& b : BoardPoints(7, 6, o.square_mm)) {
    const auto px = truth.Project(Eigen::Vector3d(b.x - 6.0, b.y - 5.0, 3000.0));
    far.corners_px.emplace_back(static_cast<float>(px->x()), static_cast<float>(px->y()));
  }
  set.views.insert(set.views.begin() + 4, far);
  const absl::StatusOr<CalibrationResult> r = CalibrateFromCorners(o, {320, 320}, set.views);
  ASSERT_TRUE(r.ok()) << r.status();
  std::printf("drop test: %s", r->Report().c_str());
  EXPECT_EQ(r->views_detected, 11);
  int dropped = 0;
  for (const ViewResult& v : r->views) {
    EXPECT_TRUE(v.detected);
    if (v.used) {
      EXPECT_EQ(v.rejection, "") << v.name;
    } else {
      ++dropped;
      EXPECT_THAT(v.rejection, HasSubstr("dropped: ill-conditioned")) << v.name;
      EXPECT_THAT(v.rejection, HasSubstr("input array")) << v.name;
    }
  }
  EXPECT_GE(dropped, 1);
  EXPECT_EQ(r->views_used, 11 - dropped);
  EXPECT_EQ(r->solver_runs, 1 + dropped);  // one retry per named view, no leave-one-out
  EXPECT_NEAR(r->camera.fx_px(), truth.fx_px(), 0.5);
  EXPECT_LT(r->rms_px, 0.1);
}

TEST(CalibrateFromCorners, TooFewViewsIsFailedPrecondition) {
  CalibrationOptions o;
  SyntheticSet set = RenderBoards(TrueCapsuleCamera(), o, 2, 40.0, 0.05, 3);
  set.views.push_back({"empty", {}, "no 7x6 board found"});
  const auto r = CalibrateFromCorners(o, {320, 320}, set.views);
  EXPECT_TRUE(absl::IsFailedPrecondition(r.status())) << r.status();
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("2 of 3 detected"));
}

TEST(CalibrateFromCorners, RecoversAKnownPinholeCamera) {
  const Camera truth = *Camera::Create(CameraModel::kPinhole, 640, 480, 520.0, 518.0, 322.5, 241.0,
                                       {-0.28, 0.09, 0.0005, -0.0003, 0.0});
  CalibrationOptions o;
  o.model = CameraModel::kPinhole;
  o.detection.board_cols = 9;
  o.detection.board_rows = 6;
  o.square_mm = 25.0;
  const SyntheticSet set = RenderBoards(truth, o, 12, 25.0, 0.05, 5);
  ASSERT_EQ(set.views.size(), 12u);
  const auto r = CalibrateFromCorners(o, {640, 480}, set.views);
  ASSERT_TRUE(r.ok()) << r.status();
  std::printf("synthetic pinhole: %s", r->Report().c_str());
  EXPECT_LT(r->rms_px, 0.09);
  EXPECT_NEAR(r->camera.fx_px(), 520.0, 0.5);
  EXPECT_NEAR(r->camera.fy_px(), 518.0, 0.5);
  EXPECT_NEAR(r->camera.cx_px(), 322.5, 0.5);
  EXPECT_NEAR(r->camera.cy_px(), 241.0, 0.5);
  EXPECT_NEAR(r->camera.distortion()[0], -0.28, 0.005);
  EXPECT_NEAR(r->camera.distortion()[1], 0.09, 0.01);
  ExpectProjectionAgreesWithOpenCv(*r, o);
  ExpectRoundTripsThroughCameraYaml(r->camera, "synthetic_pinhole");
}

// ---------------------------------------------------------------------------------------------
// Real capsule and fisheye boards (../shared/data/calibration).

struct RealSet {
  std::optional<absl::StatusOr<CalibrationResult>> result;
  CalibrationOptions options;
  double seconds = 0.0;
};

// Each set is detected and calibrated once for all the tests that look at it.
const RealSet& Calibrated(const std::string& sub, int cols, int rows, double square_mm) {
  static auto* cache = new std::map<std::string, RealSet>();
  auto it = cache->find(sub);
  if (it != cache->end()) return it->second;
  RealSet& set = (*cache)[sub];
  set.options.detection.board_cols = cols;
  set.options.detection.board_rows = rows;
  set.options.square_mm = square_mm;
  const auto start = std::chrono::steady_clock::now();
  const auto images = ReadCalibrationImages(DataDir(sub));
  if (!images.ok()) {
    set.result = images.status();
  } else {
    set.result = CalibrateFisheye(set.options, *images);
  }
  set.seconds = Seconds(start);
  if (set.result->ok()) {
    std::printf("%s (%.2f s):\n%s", sub.c_str(), set.seconds, (*set.result)->Report().c_str());
  }
  return set;
}

#define SKIP_WITHOUT(sub)                                              \
  if (!fs::is_directory(DataDir(sub))) {                               \
    GTEST_SKIP() << "shared calibration data absent: " << DataDir(sub) \
                 << " (see ../shared/data/README.md)";                 \
  }

TEST(RealMiroCam, DetectsAndCalibratesLikeTheReference) {
  SKIP_WITHOUT("endoslam-capsule/MiroCam");
  const RealSet& s = Calibrated("endoslam-capsule/MiroCam", 7, 6, 2.0);
  ASSERT_TRUE(s.result->ok()) << s.result->status();
  const CalibrationResult& r = **s.result;
  // Reference: findChessboardCorners finds 8 of 10, cv::fisheye RMS 0.61 px on them,
  // fx 139.2 fy 139.1 cx 161.5 cy 159.7.
  EXPECT_EQ(r.views.size(), 10u);
  EXPECT_GE(r.views_detected, 8);
  EXPECT_GE(r.views_used, 8);
  EXPECT_LT(r.rms_px, 1.0);
  EXPECT_NEAR(r.camera.fx_px(), 139.2, 4.0);
  EXPECT_NEAR(r.camera.fy_px(), 139.1, 4.0);
  EXPECT_NEAR(r.camera.cx_px(), 161.5, 4.0);
  EXPECT_NEAR(r.camera.cy_px(), 159.7, 4.0);
  for (const ViewResult& v : r.views) {
    if (v.detected && !v.used) {
      EXPECT_THAT(v.rejection, HasSubstr("dropped")) << v.name;
    }
    if (!v.detected) {
      EXPECT_THAT(v.rejection, HasSubstr("no 7x6 board")) << v.name;
    }
  }
  ExpectProjectionAgreesWithOpenCv(r, s.options);
  ExpectRoundTripsThroughCameraYaml(r.camera, "mirocam");
}

TEST(RealGoPro, DetectsAndCalibratesLikeTheReference) {
  SKIP_WITHOUT("gopro-fisheye-24");
  const RealSet& s = Calibrated("gopro-fisheye-24", 15, 9, 26.0);
  ASSERT_TRUE(s.result->ok()) << s.result->status();
  const CalibrationResult& r = **s.result;
  // Reference: 22 of 24 detected, RMS 0.303 px, fx 436.93 fy 435.71 cx 493.70 cy 379.18.
  EXPECT_EQ(r.views.size(), 24u);
  EXPECT_GE(r.views_detected, 20);
  EXPECT_GE(r.views_used, 20);
  EXPECT_LT(r.rms_px, 0.5);
  EXPECT_NEAR(r.camera.fx_px(), 436.9, 5.0);
  EXPECT_NEAR(r.camera.fy_px(), 435.7, 5.0);
  EXPECT_NEAR(r.camera.cx_px(), 493.7, 5.0);
  EXPECT_NEAR(r.camera.cy_px(), 379.2, 5.0);
  // A GoPro fisheye: well over 120 degrees across.
  EXPECT_GT(r.fov_horizontal_deg, 120.0);
  ExpectProjectionAgreesWithOpenCv(r, s.options);
  ExpectRoundTripsThroughCameraYaml(r.camera, "gopro");
}

TEST(RealPillCam, FindsTheSmallBlurryBoards) {
  SKIP_WITHOUT("endoslam-capsule/PillCam");
  // Square size not stated: 1 mm (the intrinsics do not depend on it).
  for (const auto& [sub, total, expected] :
       {std::tuple{"endoslam-capsule/PillCam/Cam1/*.bmp", 7, 6},
        std::tuple{"endoslam-capsule/PillCam/Cam2/*.bmp", 9, 8}}) {
    const RealSet& s = Calibrated(sub, 8, 6, 1.0);
    ASSERT_TRUE(s.result->ok()) << sub << ": " << s.result->status();
    const CalibrationResult& r = **s.result;
    EXPECT_EQ(static_cast<int>(r.views.size()), total) << sub;
    EXPECT_GE(r.views_detected, expected) << sub;
    EXPECT_LT(r.rms_px, 1.0) << sub;
    ExpectProjectionAgreesWithOpenCv(r, s.options);
  }
}

}  // namespace
}  // namespace haustra::calib
