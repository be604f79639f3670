#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "core/io/lumen_csv.h"
#include "tests/io/io_test_util.h"

namespace haustra::io {
namespace {

using ::testing::HasSubstr;
using namespace ::haustra::io::testing;  // NOLINT(build/namespaces)

// The Blender tool's layout (../shared/tools/blender/lumen_truth.py), a comment line and a
// frame out of view.
TEST(LumenCsv, ReadsTheBlenderLayout) {
  const std::string path = FreshDir("lumen") + "/lumen.csv";
  WriteFile(path,
            "index,u_px,v_px,in_view,ahead_mm\n"
            "0,167.54,159.5,1,150.0\n"
            "# a comment\n"
            "\n"
            "1,-12.25,400.75,0,87.5\n");
  absl::StatusOr<std::vector<LumenTruth>> rows = ReadLumenCsv(path);
  ASSERT_TRUE(rows.ok()) << rows.status();
  ASSERT_EQ(rows->size(), 2u);
  EXPECT_EQ((*rows)[0].index, 0);
  EXPECT_DOUBLE_EQ((*rows)[0].centre_px.x(), 167.54);
  EXPECT_DOUBLE_EQ((*rows)[0].centre_px.y(), 159.5);
  EXPECT_TRUE((*rows)[0].in_view);
  EXPECT_DOUBLE_EQ((*rows)[0].ahead_mm, 150.0);
  EXPECT_EQ((*rows)[1].index, 1);
  EXPECT_FALSE((*rows)[1].in_view);
  EXPECT_DOUBLE_EQ((*rows)[1].centre_px.x(), -12.25);
  EXPECT_DOUBLE_EQ((*rows)[1].ahead_mm, 87.5);
}

TEST(LumenCsv, ColumnsByHeaderNameOrInTheDocumentedOrder) {
  const std::string dir = FreshDir("lumen");
  WriteFile(dir + "/named.csv", "in_view,v_px,index,u_px\n1,20.5,4,10.25\n");
  absl::StatusOr<std::vector<LumenTruth>> named = ReadLumenCsv(dir + "/named.csv");
  ASSERT_TRUE(named.ok()) << named.status();
  ASSERT_EQ(named->size(), 1u);
  EXPECT_EQ((*named)[0].index, 4);
  EXPECT_DOUBLE_EQ((*named)[0].centre_px.x(), 10.25);
  EXPECT_DOUBLE_EQ((*named)[0].centre_px.y(), 20.5);
  EXPECT_DOUBLE_EQ((*named)[0].ahead_mm, 150.0);  // no ahead_mm column
  WriteFile(dir + "/bare.csv", "2,1.5,2.5,1,149.0\n");
  absl::StatusOr<std::vector<LumenTruth>> bare = ReadLumenCsv(dir + "/bare.csv");
  ASSERT_TRUE(bare.ok()) << bare.status();
  ASSERT_EQ(bare->size(), 1u);
  EXPECT_EQ((*bare)[0].index, 2);
  EXPECT_DOUBLE_EQ((*bare)[0].centre_px.y(), 2.5);
  EXPECT_DOUBLE_EQ((*bare)[0].ahead_mm, 149.0);
}

TEST(LumenCsv, WriteThenReadRoundTripsWithNanOutOfView) {
  const std::string path = FreshDir("lumen") + "/lumen.csv";
  std::vector<LumenTruth> rows(2);
  rows[0] = LumenTruth{0, Eigen::Vector2d(12.346, 67.891), true, 150.0};
  rows[1] = LumenTruth{1, Eigen::Vector2d::Constant(std::nan("")), false, 120.5};
  ASSERT_TRUE(WriteLumenCsv(path, rows).ok());
  EXPECT_EQ(ReadFileText(path),
            "index,u_px,v_px,in_view,ahead_mm\n0,12.35,67.89,1,150.0\n1,nan,nan,0,120.5\n");
  absl::StatusOr<std::vector<LumenTruth>> back = ReadLumenCsv(path);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), 2u);
  EXPECT_NEAR((*back)[0].centre_px.x(), 12.35, 1e-12);
  EXPECT_FALSE((*back)[1].in_view);
  EXPECT_TRUE(std::isnan((*back)[1].centre_px.x()));
  rows[1].in_view = true;  // in view without a finite centre
  EXPECT_FALSE(WriteLumenCsv(path, rows).ok());
}

// Each broken file is rejected with its path, the line and what is wrong.
TEST(LumenCsv, MalformedLinesAreClearErrors) {
  const std::string dir = FreshDir("lumen");
  struct Case {
    std::string text, message;
  };
  const std::string header = "index,u_px,v_px,in_view,ahead_mm\n0,1,2,1,150\n";
  const std::vector<Case> cases = {
      {header + "1,3,4\n", "line 3: expected 5 comma-separated fields, got 3"},
      {header + "x,3,4,1,150\n", "line 3: bad index \"x\""},
      {header + "1,3,4,2,150\n", "line 3: in_view must be 0 or 1, got \"2\""},
      {header + "1,abc,4,1,150\n", "line 3: bad u_px \"abc\""},
      {header + "1,3,nan,1,150\n", "line 3: bad v_px \"nan\""},
      {header + "1,3,4,1,far\n", "line 3: bad ahead_mm \"far\""},
      {header + "0,3,4,1,150\n", "line 3: index 0 repeated"},
      {"index,u_px,in_view\n0,1,1\n", "line 1: header lacks the column \"v_px\""},
  };
  for (const Case& c : cases) {
    const std::string path = dir + "/bad.csv";
    WriteFile(path, c.text);
    absl::StatusOr<std::vector<LumenTruth>> rows = ReadLumenCsv(path);
    ASSERT_FALSE(rows.ok()) << c.text;
    EXPECT_EQ(rows.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(rows.status().message()), HasSubstr(path));
    EXPECT_THAT(std::string(rows.status().message()), HasSubstr(c.message));
  }
  EXPECT_FALSE(ReadLumenCsv(dir + "/missing.csv").ok());
}

}  // namespace
}  // namespace haustra::io
