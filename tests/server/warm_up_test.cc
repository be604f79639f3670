// The server's warm-up (server/warm_up.h): every thread runs its own reconstructor over every
// phantom frame, in order; a failure anywhere fails the warm-up; the real pipeline poses the
// phantom's frames.
#include "server/warm_up.h"

#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/pipeline/pipelines.h"

namespace haustra::server {
namespace {

using ::testing::HasSubstr;

// Records which thread ran which frame indices; fails frame `fail_at` (-1: none).
struct Record {
  std::mutex mu;
  std::map<int, std::vector<int64_t>> indices_by_reconstructor;
  std::map<int, std::set<std::thread::id>> threads_by_reconstructor;
  int made = 0;
};

class RecordingReconstructor final : public Reconstructor {
 public:
  RecordingReconstructor(Record* record, int id, int fail_at) : record_(record), id_(id), fail_at_(fail_at) {}
  absl::StatusOr<FrameResult> ProcessFrame(const FrameInput& frame) override {
    {
      std::lock_guard<std::mutex> lock(record_->mu);
      record_->indices_by_reconstructor[id_].push_back(frame.index);
      record_->threads_by_reconstructor[id_].insert(std::this_thread::get_id());
    }
    if (frame.index == fail_at_) return absl::InternalError("broken pipeline");
    if (frame.image.empty() || frame.image.cols != 320 || frame.image.rows != 320)
      return absl::InvalidArgumentError("not a 320 x 320 frame");
    FrameResult r;
    r.index = frame.index;
    r.has_pose = frame.index % 2 == 0;
    return r;
  }
  ReconstructionModel Model() const override { return {}; }
  std::string_view pipeline_name() const override { return "recording"; }

 private:
  Record* record_;
  int id_;
  int fail_at_;
};

ReconstructorFactory RecordingFactory(Record* record, int fail_at) {
  return [record, fail_at](std::string_view, const Camera&, const LightCalibration&,
                           const PipelineOptions&) -> absl::StatusOr<std::unique_ptr<Reconstructor>> {
    std::lock_guard<std::mutex> lock(record->mu);
    return std::make_unique<RecordingReconstructor>(record, record->made++, fail_at);
  };
}

TEST(WarmUpTest, EachThreadRunsItsOwnReconstructorOverEveryFrameInOrder) {
  Record record;
  absl::StatusOr<WarmUpReport> report = WarmUp(RecordingFactory(&record, -1), "bam", 3, 4);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->frames, 12);
  EXPECT_EQ(report->posed, 6);  // frames 0 and 2 of each thread
  EXPECT_GT(report->seconds, 0.0);
  ASSERT_EQ(record.made, 3);
  std::set<std::thread::id> threads;
  for (const auto& [id, indices] : record.indices_by_reconstructor) {
    EXPECT_EQ(indices, (std::vector<int64_t>{0, 1, 2, 3})) << "reconstructor " << id;
    ASSERT_EQ(record.threads_by_reconstructor[id].size(), 1u);
    threads.insert(*record.threads_by_reconstructor[id].begin());
  }
  EXPECT_EQ(threads.size(), 3u);
  EXPECT_EQ(threads.count(std::this_thread::get_id()), 0u);
}

TEST(WarmUpTest, AFailingFrameFailsTheWarmUpNamingIt) {
  Record record;
  absl::StatusOr<WarmUpReport> report = WarmUp(RecordingFactory(&record, 1), "bam", 2, 3);
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(std::string(report.status().message()), HasSubstr("warm-up frame 1: broken pipeline"));
}

TEST(WarmUpTest, AFactoryErrorFailsTheWarmUp) {
  ReconstructorFactory refusing = [](std::string_view, const Camera&, const LightCalibration&,
                                     const PipelineOptions&) -> absl::StatusOr<std::unique_ptr<Reconstructor>> {
    return absl::InvalidArgumentError("unknown pipeline");
  };
  absl::StatusOr<WarmUpReport> report = WarmUp(refusing, "nope", 2, 2);
  ASSERT_FALSE(report.ok());
  EXPECT_THAT(std::string(report.status().message()), HasSubstr("unknown pipeline"));
}

TEST(WarmUpTest, BadArgumentsAreRefused) {
  Record record;
  EXPECT_EQ(WarmUp(RecordingFactory(&record, -1), "bam", 0, 4).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(WarmUp(RecordingFactory(&record, -1), "bam", 1, 1).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(record.made, 0);
}

// The real default pipeline on the phantom: every frame after the reference gets a pose.
TEST(WarmUpTest, TheBamPipelinePosesThePhantomFrames) {
  ReconstructorFactory real = [](std::string_view pipeline, const Camera& camera,
                                 const LightCalibration& light, const PipelineOptions& options) {
    return MakeReconstructor(pipeline, camera, light, options);
  };
  absl::StatusOr<WarmUpReport> report = WarmUp(real, "bam", 2, 4);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->frames, 8);
  EXPECT_GE(report->posed, 6);
}

}  // namespace
}  // namespace haustra::server
