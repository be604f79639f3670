#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "core/io/camera_yaml.h"
#include "tests/io/io_test_util.h"

namespace haustra::io {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using namespace ::haustra::io::testing;  // NOLINT(build/namespaces)

TEST(CameraYaml, KannalaBrandtWithMaskRoundTrips) {
  const std::string dir = FreshDir("cam");
  const Camera cam = KbCamera(/*with_mask=*/true);
  ASSERT_TRUE(WriteCameraYaml(dir + "/camera.yaml", cam, "mask.png").ok());
  EXPECT_TRUE(fs::exists(dir + "/mask.png"));
  absl::StatusOr<Camera> back = ReadCameraYaml(dir + "/camera.yaml");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->model(), CameraModel::kKannalaBrandt);
  EXPECT_EQ(back->width_px(), 64);
  EXPECT_EQ(back->height_px(), 48);
  EXPECT_DOUBLE_EQ(back->fx_px(), 20.5);
  EXPECT_DOUBLE_EQ(back->fy_px(), 21.25);
  EXPECT_DOUBLE_EQ(back->cx_px(), 31.75);
  EXPECT_DOUBLE_EQ(back->cy_px(), 23.5);
  ASSERT_EQ(back->distortion().size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_DOUBLE_EQ(back->distortion()[i], cam.distortion()[i]);
  EXPECT_TRUE(back->has_explicit_fov());
  EXPECT_NEAR(back->fov_deg(), cam.fov_deg(), 1e-9);
  ASSERT_FALSE(back->mask().empty());
  EXPECT_EQ(cv::countNonZero(back->mask() != cam.mask()), 0);
  EXPECT_EQ(back->mask().at<uint8_t>(24, 32), 255);
  EXPECT_EQ(back->mask().at<uint8_t>(0, 0), 0);
}

TEST(CameraYaml, PinholeRoundTripsWithFourAndFiveCoefficients) {
  const std::string dir = FreshDir("cam");
  for (const std::vector<double>& d : {std::vector<double>{0.1, -0.05, 0.001, 0.002},
                                       std::vector<double>{0.1, -0.05, 0.001, 0.002, 0.03}}) {
    absl::StatusOr<Camera> cam =
        Camera::Create(CameraModel::kPinhole, 100, 80, 90.0, 91.0, 49.5, 39.5, d);
    ASSERT_TRUE(cam.ok()) << cam.status();
    ASSERT_TRUE(WriteCameraYaml(dir + "/camera.yaml", *cam).ok());
    EXPECT_FALSE(fs::exists(dir + "/mask.png"));
    absl::StatusOr<Camera> back = ReadCameraYaml(dir + "/camera.yaml");
    ASSERT_TRUE(back.ok()) << back.status();
    EXPECT_EQ(back->model(), CameraModel::kPinhole);
    EXPECT_DOUBLE_EQ(back->fx_px(), 90.0);
    EXPECT_DOUBLE_EQ(back->fy_px(), 91.0);
    EXPECT_FALSE(back->has_explicit_fov());
    EXPECT_TRUE(back->mask().empty());
    ASSERT_EQ(back->distortion().size(), 5u);  // Camera stores k3 (0 when 4 were given)
    for (size_t i = 0; i < d.size(); ++i) EXPECT_DOUBLE_EQ(back->distortion()[i], d[i]);
  }
}

TEST(CameraYaml, ReadsEquidistantWithoutDAndPlainSequences) {
  const std::string dir = FreshDir("cam");
  WriteFile(dir + "/camera.yaml",
            "%YAML:1.0\n---\nmodel: equidistant\nimage_width: 320\nimage_height: 320\n"
            "K: [ 100., 0., 159.5, 0., 100., 159.5, 0., 0., 1. ]\nfov_deg: 160\n");
  absl::StatusOr<Camera> cam = ReadCameraYaml(dir + "/camera.yaml");
  ASSERT_TRUE(cam.ok()) << cam.status();
  EXPECT_EQ(cam->model(), CameraModel::kKannalaBrandt);
  for (double d : cam->distortion()) EXPECT_EQ(d, 0.0);
  EXPECT_NEAR(cam->fov_deg(), 160.0, 1e-9);
  // Equidistant: a ray 45 degrees off axis lands at r = f * pi/4.
  const std::optional<Eigen::Vector2d> px = cam->Project(Eigen::Vector3d(1.0, 0.0, 1.0));
  ASSERT_TRUE(px.has_value());
  EXPECT_NEAR(px->x() - 159.5, 100.0 * M_PI / 4.0, 1e-6);
}

}  // namespace
}  // namespace haustra::io
