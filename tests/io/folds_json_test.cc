#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>

#include "core/common/geometry.h"
#include "core/io/folds_json.h"
#include "tests/io/io_test_util.h"

namespace haustra::io {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using namespace ::haustra::io::testing;  // NOLINT(build/namespaces)

TEST(FoldsJson, RoundTrips) {
  const std::string dir = FreshDir("folds");
  FoldSet set;
  set.scale = "relative";
  FoldRing a;  // a ground-truth ring: frames unknown
  a.label = 3;
  a.points_world_mm = Circle(20.0, 30.0, 16);
  a.closed = true;
  a.circumference_mm = PolylineLength(a.points_world_mm, true);
  FoldRing b;
  b.label = 7;
  b.points_world_mm = {{0, 0, 10}, {1.25, 0, 10}, {1.25, 2.5, 10.5}};
  b.closed = false;
  b.circumference_mm = 99.5;
  b.first_frame = 2;
  b.last_frame = 9;
  b.observations = 8;
  b.confidence = 0.375;
  set.folds = {a, b};
  ASSERT_TRUE(WriteFoldsJson(dir + "/folds.json", set).ok());
  // The unknown frames of ring a are left out, not written as -1.
  const std::string text = ReadFileText(dir + "/folds.json");
  EXPECT_EQ(text.find("\"first_frame\""), text.rfind("\"first_frame\""));
  EXPECT_EQ(text.find("\": -1"), std::string::npos);
  absl::StatusOr<FoldSet> back = ReadFoldsJson(dir + "/folds.json");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->frame, "world");
  EXPECT_EQ(back->scale, "relative");
  ASSERT_EQ(back->folds.size(), 2u);
  EXPECT_EQ(back->folds[0].label, 3);
  EXPECT_TRUE(back->folds[0].closed);
  // The closed polyline: 16 chords of a radius-20 circle.
  EXPECT_NEAR(back->folds[0].circumference_mm, 16 * 2 * 20.0 * std::sin(M_PI / 16), 1e-9);
  EXPECT_EQ(back->folds[0].first_frame, -1);
  EXPECT_EQ(back->folds[0].last_frame, -1);
  EXPECT_EQ(back->folds[0].observations, 0);
  EXPECT_EQ(back->folds[0].confidence, -1.0);
  ASSERT_EQ(back->folds[0].points_world_mm.size(), 16u);
  for (int i = 0; i < 16; ++i) {
    EXPECT_LT((back->folds[0].points_world_mm[i] - a.points_world_mm[i]).norm(), 1e-12);
  }
  EXPECT_EQ(back->folds[1].label, 7);
  EXPECT_FALSE(back->folds[1].closed);
  EXPECT_DOUBLE_EQ(back->folds[1].circumference_mm, 99.5);
  EXPECT_EQ(back->folds[1].first_frame, 2);
  EXPECT_EQ(back->folds[1].last_frame, 9);
  EXPECT_EQ(back->folds[1].observations, 8);
  EXPECT_EQ(back->folds[1].confidence, 0.375);
  EXPECT_EQ(back->folds[1].points_world_mm[2], Eigen::Vector3d(1.25, 2.5, 10.5));
}

TEST(FoldsJson, ReadsMinimalFileWithDefaults) {
  const std::string dir = FreshDir("folds");
  WriteFile(dir + "/folds.json", R"({"folds": [{"points_world": [[0,0,1],[1,0,1],[1,1,1]]}]})");
  absl::StatusOr<FoldSet> set = ReadFoldsJson(dir + "/folds.json");
  ASSERT_TRUE(set.ok()) << set.status();
  EXPECT_EQ(set->scale, "metric");
  ASSERT_EQ(set->folds.size(), 1u);
  EXPECT_EQ(set->folds[0].label, 0);
  EXPECT_TRUE(set->folds[0].closed);
  // No circumference_mm: the closed polyline's length, 1 + 1 + sqrt(2).
  EXPECT_NEAR(set->folds[0].circumference_mm, 2.0 + std::sqrt(2.0), 1e-12);
  EXPECT_EQ(set->folds[0].first_frame, -1);
  // An open ring without circumference_mm: the open polyline's length.
  WriteFile(dir + "/folds.json",
            R"({"folds": [{"points_world": [[0,0,1],[1,0,1],[1,1,1]], "closed": false}]})");
  set = ReadFoldsJson(dir + "/folds.json");
  ASSERT_TRUE(set.ok()) << set.status();
  EXPECT_NEAR(set->folds[0].circumference_mm, 2.0, 1e-12);
}

TEST(FoldsJson, RejectsBadJsonAndBadPoints) {
  const std::string dir = FreshDir("folds");
  WriteFile(dir + "/folds.json", R"({"folds": [ {"points_world": [[0,0,1]] )");
  EXPECT_THAT(ReadFoldsJson(dir + "/folds.json").status().message(),
              HasSubstr("folds.json: bad JSON"));
  WriteFile(dir + "/folds.json", R"({"folds": [{"points_world": [[0,0]]}]})");
  EXPECT_THAT(ReadFoldsJson(dir + "/folds.json").status().message(),
              HasSubstr("folds[0]: points_world[0]"));
  WriteFile(dir + "/folds.json",
            R"({"folds": [{"points_world": [[0,0,1],[1,0,1],[1,1,1]], "confidence": 1.5}]})");
  EXPECT_THAT(ReadFoldsJson(dir + "/folds.json").status().message(),
              HasSubstr("\"confidence\" must be in [0, 1]"));
  WriteFile(dir + "/folds.json", R"({"units": "cm", "folds": []})");
  EXPECT_THAT(ReadFoldsJson(dir + "/folds.json").status().message(), HasSubstr("units"));
}

}  // namespace
}  // namespace haustra::io
