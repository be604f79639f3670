#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "core/common/geometry.h"
#include "core/io/tum.h"
#include "tests/io/io_test_util.h"

namespace haustra::io {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using namespace ::haustra::io::testing;  // NOLINT(build/namespaces)

TEST(Tum, RoundTripsToNanoPrecision) {
  const std::string dir = FreshDir("tum");
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<PoseStamped> poses;
  for (int i = 0; i < 20; ++i) {
    PoseStamped p;
    p.timestamp_s = i / 30.0;
    p.world_from_cam = MakeIsometry(Eigen::Vector3d(u(rng), u(rng), u(rng)) * 2.0,
                                    Eigen::Vector3d(u(rng), u(rng), u(rng)) * 300.0);
    poses.push_back(p);
  }
  ASSERT_TRUE(WriteTum(dir + "/t.txt", poses, {"a comment"}).ok());
  EXPECT_THAT(ReadFileText(dir + "/t.txt"), ::testing::StartsWith("# a comment\n"));
  absl::StatusOr<std::vector<PoseStamped>> back = ReadTum(dir + "/t.txt");
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_NEAR((*back)[i].timestamp_s, poses[i].timestamp_s, 1e-9);
    EXPECT_LT(((*back)[i].world_from_cam.matrix() - poses[i].world_from_cam.matrix())
                  .cwiseAbs()
                  .maxCoeff(),
              1e-9);
  }
}

TEST(Tum, ReadsCommentsAndKnownQuaternion) {
  const std::string dir = FreshDir("tum");
  // 90 degrees about z: qz = qw = sqrt(1/2).
  WriteFile(dir + "/t.txt",
            "# timestamp tx ty tz qx qy qz qw\n\n"
            "0.5 1 2 3 0 0 0.70710678118654752 0.70710678118654752\n");
  absl::StatusOr<std::vector<PoseStamped>> poses = ReadTum(dir + "/t.txt");
  ASSERT_TRUE(poses.ok()) << poses.status();
  ASSERT_EQ(poses->size(), 1u);
  EXPECT_DOUBLE_EQ((*poses)[0].timestamp_s, 0.5);
  const Eigen::Vector3d x = (*poses)[0].world_from_cam * Eigen::Vector3d(1, 0, 0);
  EXPECT_NEAR((x - Eigen::Vector3d(1, 3, 3)).norm(), 0.0, 1e-12);  // R x = y, plus t
}

TEST(Tum, MalformedLineNamesFileAndLine) {
  const std::string dir = FreshDir("tum");
  WriteFile(dir + "/poses.txt", "# header\n0 0 0 0 0 0 0 1\n0.2 0 0 0 0 0 1\n");
  absl::StatusOr<std::vector<PoseStamped>> poses = ReadTum(dir + "/poses.txt");
  ASSERT_FALSE(poses.ok());
  EXPECT_THAT(poses.status().message(), HasSubstr("poses.txt line 3"));
  WriteFile(dir + "/poses.txt", "0 0 0 0 0 0 0 1\n0.2 0 zero 0 0 0 0 1\n");
  poses = ReadTum(dir + "/poses.txt");
  ASSERT_FALSE(poses.ok());
  EXPECT_THAT(poses.status().message(), HasSubstr("line 2"));
  EXPECT_THAT(poses.status().message(), HasSubstr("zero"));
  WriteFile(dir + "/poses.txt", "0 0 0 0 0 0 0 2\n");
  EXPECT_THAT(ReadTum(dir + "/poses.txt").status().message(), HasSubstr("unit length"));
}

}  // namespace
}  // namespace haustra::io
