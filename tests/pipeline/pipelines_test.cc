// The pipelines by name (MakeReconstructor) and what every pipeline does with frames it cannot
// use.
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/pipeline/pipelines.h"
#include "core/synth/sequence_writer.h"

namespace haustra {
namespace {

Camera PhantomCamera() { return *synth::DefaultCamera(320, 320); }

TEST(ReconstructorTest, KnowsItsPipelinesAndRejectsOthers) {
  EXPECT_THAT(PipelineNames(), ::testing::UnorderedElementsAre("bam", "single-frame"));
  for (const auto& name : PipelineNames()) {
    auto rec = MakeReconstructor(name, PhantomCamera(), LightCalibration{}, PipelineOptions{});
    ASSERT_TRUE(rec.ok()) << name << ": " << rec.status();
    EXPECT_EQ((*rec)->pipeline_name(), name);
  }
  auto bad = MakeReconstructor("sfm", PhantomCamera(), LightCalibration{}, PipelineOptions{});
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  PipelineOptions wrong_depth;
  wrong_depth.depth_model = "shading";
  EXPECT_EQ(MakeReconstructor("bam", PhantomCamera(), {}, wrong_depth).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ReconstructorTest, BadFramesGiveAStatusAndTheSessionGoesOn) {
  for (const auto& name : PipelineNames()) {
    auto rec = *MakeReconstructor(name, PhantomCamera(), LightCalibration{}, PipelineOptions{});
    // Wrong size or type: an error, not a result.
    EXPECT_EQ(rec->ProcessFrame({cv::Mat(100, 100, CV_8UC1, cv::Scalar(80)), 0, 0.0}).status().code(),
              absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(rec->ProcessFrame({cv::Mat(320, 320, CV_16UC1, cv::Scalar(80)), 0, 0.0}).status().code(),
              absl::StatusCode::kInvalidArgument);
    // Black, saturated and featureless frames: a result that says so.
    int64_t index = 0;
    for (const cv::Scalar& value : {cv::Scalar(0), cv::Scalar(255), cv::Scalar(90)}) {
      auto r = rec->ProcessFrame({cv::Mat(320, 320, CV_8UC1, value), index, index * 0.2});
      ASSERT_TRUE(r.ok()) << r.status();
      EXPECT_TRUE(r->status == FrameStatus::kBadImage || r->status == FrameStatus::kNoLumen) << FrameStatusName(r->status);
      EXPECT_FALSE(r->has_pose);
      EXPECT_TRUE(r->contours.empty());
      ++index;
    }
    // Noise without structure.
    cv::Mat noise(320, 320, CV_8UC3);
    cv::randu(noise, 0, 255);
    auto r = rec->ProcessFrame({noise, index++, 1.0});
    ASSERT_TRUE(r.ok());
    EXPECT_NE(r->status, FrameStatus::kOk);
    // Out of order.
    EXPECT_EQ(rec->ProcessFrame({noise, 0, 0.0}).status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_TRUE(rec->Model().trajectory.empty());
  }
}

}  // namespace
}  // namespace haustra
