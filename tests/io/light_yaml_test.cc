#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "core/io/light_yaml.h"
#include "tests/io/io_test_util.h"

namespace haustra::io {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using namespace ::haustra::io::testing;  // NOLINT(build/namespaces)

TEST(LightYaml, RoundTripsAndRequiresC) {
  const std::string dir = FreshDir("light");
  LightCalibration light;
  light.known = true;
  light.c = 1234.5;
  light.gamma = 2.2;
  light.light_offset_mm = Eigen::Vector3d(0.5, -1.25, 0.0);
  light.albedo = 0.8;
  ASSERT_TRUE(WriteLightYaml(dir + "/light.yaml", light).ok());
  absl::StatusOr<LightCalibration> back = ReadLightYaml(dir + "/light.yaml");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(back->known);
  EXPECT_DOUBLE_EQ(back->c, 1234.5);
  EXPECT_DOUBLE_EQ(back->gamma, 2.2);
  EXPECT_EQ(back->light_offset_mm, light.light_offset_mm);
  EXPECT_DOUBLE_EQ(back->albedo, 0.8);

  WriteFile(dir + "/light.yaml", "%YAML:1.0\n---\nC: 50.\n");
  back = ReadLightYaml(dir + "/light.yaml");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_DOUBLE_EQ(back->c, 50.0);
  EXPECT_DOUBLE_EQ(back->gamma, 1.0);
  EXPECT_EQ(back->light_offset_mm, Eigen::Vector3d::Zero());

  WriteFile(dir + "/light.yaml", "%YAML:1.0\n---\ngamma: 2.2\n");
  back = ReadLightYaml(dir + "/light.yaml");
  ASSERT_FALSE(back.ok());
  EXPECT_THAT(back.status().message(), HasSubstr("light.yaml"));
  EXPECT_THAT(back.status().message(), HasSubstr("\"C\""));
}

}  // namespace
}  // namespace haustra::io
