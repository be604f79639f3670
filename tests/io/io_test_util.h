// Helpers shared by the core/io tests: fresh folders, files, a masked Kannala-Brandt camera.
#pragma once

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/common/camera.h"
#include "core/common/geometry.h"

namespace haustra::io::testing {

// A fresh, empty folder per test (named after the test suite, the test and name).
inline std::string FreshDir(const std::string& name) {
  const ::testing::TestInfo* test = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::filesystem::path dir =
      std::filesystem::path(::testing::TempDir()) / "haustra_io_test" /
      (std::string(test->test_suite_name()) + "." + test->name() + "_" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

inline void WriteFile(const std::string& path, const std::string& text) {
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
}

inline std::string ReadFileText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

inline cv::Mat CircleMask(int w, int h, int radius) {
  cv::Mat mask(h, w, CV_8UC1, cv::Scalar(0));
  cv::circle(mask, cv::Point(w / 2, h / 2), radius, cv::Scalar(255), cv::FILLED);
  return mask;
}

// 64 x 48, 156 degrees, optionally with a circular mask of radius 20 px.
inline Camera KbCamera(bool with_mask) {
  absl::StatusOr<Camera> cam = Camera::Create(CameraModel::kKannalaBrandt, 64, 48, 20.5, 21.25,
                                              31.75, 23.5, {0.01, -0.002, 0.0003, -0.00004}, 156.0,
                                              with_mask ? CircleMask(64, 48, 20) : cv::Mat());
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

// n points on a circle of radius r around the z axis at depth z.
inline Points3d Circle(double radius_mm, double z_mm, int n) {
  Points3d pts;
  for (int i = 0; i < n; ++i) {
    const double a = 2.0 * M_PI * i / n;
    pts.emplace_back(radius_mm * std::cos(a), radius_mm * std::sin(a), z_mm);
  }
  return pts;
}

}  // namespace haustra::io::testing
