#include "core/common/camera.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;

Camera PillCamLike() {
  // 320 x 320, 156 degrees, mild Kannala-Brandt distortion.
  auto cam = Camera::Create(CameraModel::kKannalaBrandt, 320, 320, 118.0, 117.0, 159.2, 160.4,
                            {0.02, -0.01, 0.004, -0.001}, 156.0);
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

Camera PinholeCam() {
  auto cam = Camera::Create(CameraModel::kPinhole, 640, 480, 400.0, 405.0, 321.0, 239.0,
                            {-0.12, 0.03, 0.001, -0.0015, 0.002});
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

std::vector<Eigen::Vector3d> RaysWithin(double max_theta_rad, int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> th(0.0, max_theta_rad), ph(-kPi, kPi);
  std::vector<Eigen::Vector3d> rays;
  for (int i = 0; i < n; ++i) {
    const double t = th(rng), p = ph(rng);
    rays.emplace_back(std::sin(t) * std::cos(p), std::sin(t) * std::sin(p), std::cos(t));
  }
  return rays;
}

TEST(Camera, RejectsBadParameters) {
  EXPECT_FALSE(Camera::Create(CameraModel::kKannalaBrandt, 0, 320, 100, 100, 160, 160, {}).ok());
  EXPECT_FALSE(Camera::Create(CameraModel::kKannalaBrandt, 320, 320, -1, 100, 160, 160, {}).ok());
  EXPECT_FALSE(Camera::Create(CameraModel::kKannalaBrandt, 320, 320, 100, 100, 160, 160, {1, 2}).ok());
  EXPECT_FALSE(Camera::Create(CameraModel::kPinhole, 320, 320, 100, 100, 160, 160, {1, 2, 3}).ok());
  EXPECT_FALSE(Camera::Create(CameraModel::kPinhole, 320, 320, 100, 100, 160, 160, {}, 400).ok());
  EXPECT_FALSE(Camera::Create(CameraModel::kPinhole, 320, 320, 100, 100, 160, 160, {}, 0,
                              cv::Mat(10, 10, CV_8UC1)).ok());
  EXPECT_FALSE(ParseCameraModel("orthographic").ok());
  EXPECT_EQ(*ParseCameraModel("equidistant"), CameraModel::kKannalaBrandt);
}

TEST(Camera, KannalaBrandtRoundTrip) {
  const Camera cam = PillCamLike();
  for (const auto& ray : RaysWithin(77.0 * kPi / 180.0, 2000, 7)) {
    const auto px = cam.Project(ray * 42.0);
    ASSERT_TRUE(px);
    const auto back = cam.Unproject(*px);
    ASSERT_TRUE(back);
    EXPECT_LT((*back - ray).norm(), 1e-9);
  }
}

TEST(Camera, KannalaBrandtAgreesWithOpenCvFisheye) {
  const Camera cam = PillCamLike();
  const auto rays = RaysWithin(77.0 * kPi / 180.0, 500, 11);
  std::vector<cv::Point3d> obj;
  for (const auto& r : rays) obj.emplace_back(r.x() * 30, r.y() * 30, r.z() * 30);
  std::vector<cv::Point2d> img;
  const cv::Matx33d K = cam.K();
  const cv::Vec4d D(cam.distortion()[0], cam.distortion()[1], cam.distortion()[2],
                    cam.distortion()[3]);
  cv::fisheye::projectPoints(obj, img, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, D);
  for (size_t i = 0; i < rays.size(); ++i) {
    const auto px = cam.Project(rays[i] * 30.0);
    ASSERT_TRUE(px);
    EXPECT_NEAR(px->x(), img[i].x, 1e-6);
    EXPECT_NEAR(px->y(), img[i].y, 1e-6);
  }
  // And the inverse against cv::fisheye::undistortPoints (normalised x/z, y/z).
  std::vector<cv::Point2d> und;
  cv::fisheye::undistortPoints(img, und, K, D, cv::noArray(), cv::noArray(),
                               cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-14));
  for (size_t i = 0; i < rays.size(); ++i) {
    const auto ray = cam.Unproject(Eigen::Vector2d(img[i].x, img[i].y));
    ASSERT_TRUE(ray);
    EXPECT_NEAR(ray->x() / ray->z(), und[i].x, 1e-6);
    EXPECT_NEAR(ray->y() / ray->z(), und[i].y, 1e-6);
  }
}

TEST(Camera, EquidistantIsXuEq6) {
  // D = 0: delta_u = r_u * psi / (2 R0), with R0 the image-circle radius.
  const double psi_deg = 156.0, r0_px = 160.0;
  auto cam = Camera::Equidistant(320, 320, psi_deg, r0_px);
  ASSERT_TRUE(cam.ok());
  const double psi = psi_deg * kPi / 180.0;
  for (double r_u : {0.0, 10.0, 55.5, 100.0, 159.0}) {
    for (double phi : {0.0, 1.0, 2.5, -2.0}) {
      const Eigen::Vector2d px(cam->cx_px() + r_u * std::cos(phi), cam->cy_px() + r_u * std::sin(phi));
      const auto ray = cam->Unproject(px);
      ASSERT_TRUE(ray);
      EXPECT_NEAR(Camera::RayAngle(*ray), r_u * psi / (2 * r0_px), 1e-9);
      // Eq. 4 direction: (x sin(delta)/r, y sin(delta)/r, cos(delta)).
      if (r_u > 0) {
        const double delta = r_u * psi / (2 * r0_px);
        EXPECT_NEAR(ray->x(), std::cos(phi) * std::sin(delta), 1e-9);
        EXPECT_NEAR(ray->z(), std::cos(delta), 1e-9);
      }
    }
  }
  // Beyond the field of view there is no ray, and nothing projects there.
  EXPECT_FALSE(cam->Unproject(Eigen::Vector2d(cam->cx_px() + 170, cam->cy_px())));
  const double beyond = 80.0 * kPi / 180.0;
  EXPECT_FALSE(cam->Project(Eigen::Vector3d(std::sin(beyond), 0, std::cos(beyond))));
}

TEST(Camera, PointsBehindAreNotMirrored) {
  const Camera cam = PillCamLike();
  EXPECT_FALSE(cam.Project(Eigen::Vector3d(1, 1, -5)));
  EXPECT_FALSE(cam.Sees(Eigen::Vector3d(0, 0, -1)));
  EXPECT_TRUE(cam.Sees(Eigen::Vector3d(0, 0, 1)));
}

TEST(Camera, PinholeAgreesWithOpenCv) {
  const Camera cam = PinholeCam();
  const auto rays = RaysWithin(35.0 * kPi / 180.0, 500, 3);
  std::vector<cv::Point3d> obj;
  for (const auto& r : rays) obj.emplace_back(r.x() * 50, r.y() * 50, r.z() * 50);
  std::vector<cv::Point2d> img;
  cv::projectPoints(obj, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), cam.K(), cam.distortion(), img);
  for (size_t i = 0; i < rays.size(); ++i) {
    const auto px = cam.Project(rays[i] * 50.0);
    ASSERT_TRUE(px);
    EXPECT_NEAR(px->x(), img[i].x, 1e-6);
    EXPECT_NEAR(px->y(), img[i].y, 1e-6);
    const auto back = cam.Unproject(*px);
    ASSERT_TRUE(back);
    EXPECT_LT((*back - rays[i]).norm(), 1e-7);
  }
  std::vector<cv::Point2d> und;
  cv::undistortPoints(img, und, cam.K(), cam.distortion());
  for (size_t i = 0; i < 50; ++i) {
    const auto ray = cam.Unproject(Eigen::Vector2d(img[i].x, img[i].y));
    EXPECT_NEAR(ray->x() / ray->z(), und[i].x, 1e-3);  // OpenCV's default stops after 5 iterations
  }
}

TEST(Camera, MaskAndFovLimitValidity) {
  cv::Mat mask(320, 320, CV_8UC1, cv::Scalar(255));
  mask(cv::Rect(0, 0, 100, 100)).setTo(0);
  auto cam = Camera::Create(CameraModel::kKannalaBrandt, 320, 320, 118, 118, 159.5, 159.5,
                            {0, 0, 0, 0}, 120.0, mask);
  ASSERT_TRUE(cam.ok());
  EXPECT_FALSE(cam->IsValidPixel(Eigen::Vector2d(50, 150 - 100)));   // masked
  EXPECT_TRUE(cam->IsValidPixel(Eigen::Vector2d(159.5, 159.5)));
  EXPECT_FALSE(cam->IsValidPixel(Eigen::Vector2d(-1, 160)));          // outside the image
  // 120 degrees: theta max 60 deg -> r = 118 * pi/3 = 123.6 px.
  EXPECT_TRUE(cam->IsValidPixel(Eigen::Vector2d(159.5 + 120, 159.5)));
  EXPECT_FALSE(cam->IsValidPixel(Eigen::Vector2d(159.5 + 126, 159.5)));
  EXPECT_NEAR(cam->fov_deg(), 120.0, 1e-9);
  const cv::Mat valid = cam->ValidMask();
  EXPECT_EQ(valid.at<uint8_t>(10, 10), 0);
  EXPECT_EQ(valid.at<uint8_t>(160, 160), 255);
  const cv::Mat rays = cam->RayMap();
  const cv::Vec3f c = rays.at<cv::Vec3f>(160, 160);
  EXPECT_NEAR(c[2], 1.0, 1e-4);
  EXPECT_TRUE(std::isnan(rays.at<cv::Vec3f>(160, 319)[0]));
}

}  // namespace
}  // namespace haustra
