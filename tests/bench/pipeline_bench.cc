// Per-stage and whole-frame cost of the pipelines, one thread, at 320 x 320 and 960 x 720, on
// rendered phantom frames (motion 1, frames 0 and 10; noise on, JPEG 85).
//   pipeline_bench [--benchmark_min_time=0.01]   (a smoke run; not a ctest test)
#include <algorithm>
#include <map>
#include <memory>
#include <string>
#include <utility>

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/common/heap.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/contours.h"
#include "core/pipeline/depth.h"
#include "core/pipeline/flow.h"
#include "core/pipeline/lumen.h"
#include "core/pipeline/frame_stages.h"
#include "core/pipeline/pipelines.h"
#include "core/synth/phantom.h"
#include "core/synth/render_sequence.h"
#include "core/synth/trajectory.h"

namespace haustra {
namespace {

struct Fixture {
  Camera camera;
  std::vector<cv::Mat> frames;  // BGR
  std::vector<cv::Mat> gray;
};

// Renders (once per size) frames 0..kFrames-1 of motion 1.
constexpr int kFrames = 12;
const Fixture& GetFixture(int width, int height) {
  static std::map<std::pair<int, int>, std::unique_ptr<Fixture>> cache;  // benchmark-local cache
  auto& slot = cache[{width, height}];
  if (slot) return *slot;
  slot = std::make_unique<Fixture>();
  slot->camera = *synth::DefaultCamera(width, height);
  synth::PhantomOptions po;
  po.parallel = true;
  const auto phantom = synth::Phantom::Create(po);
  synth::TrajectoryOptions to;
  to.motion = "1";
  const auto traj = synth::MakeTrajectory(to, phantom->centreline());
  const auto rays = synth::CameraRays::Create(slot->camera);
  for (int i = 0; i < kFrames; ++i) {
    auto f = phantom->Render(*rays, traj->world_from_cam[i], 100 + i);
    cv::Mat img = synth::JpegRoundTrip(f->image, 85);
    cv::Mat g;
    cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
    slot->frames.push_back(img);
    slot->gray.push_back(g);
  }
  return *slot;
}

// One OpenCV thread and the freed heap kept, as the server runs its frames.
void SingleThread() {
  cv::setNumThreads(1);
  RetainFreedHeap(kDefaultMallocRetainMib);
}

void BM_Lumen(benchmark::State& state) {
  SingleThread();
  const Fixture& fx = GetFixture(state.range(0), state.range(1));
  const cv::Mat mask = fx.camera.ValidMask();
  for (auto _ : state) benchmark::DoNotOptimize(DetectLumen(fx.gray[0], mask, LumenOptions{}));
}

// As the pipeline calls it: with the previous frame's lumen as the prior.
void BM_LumenWithPrior(benchmark::State& state) {
  SingleThread();
  const Fixture& fx = GetFixture(state.range(0), state.range(1));
  const cv::Mat mask = fx.camera.ValidMask();
  const Lumen prior = *DetectLumen(fx.gray[0], mask, LumenOptions{});
  for (auto _ : state) {
    benchmark::DoNotOptimize(DetectLumen(fx.gray[1], mask, LumenOptions{}, &prior));
  }
}

void BM_Contours(benchmark::State& state) {
  SingleThread();
  const Fixture& fx = GetFixture(state.range(0), state.range(1));
  const cv::Mat mask = fx.camera.ValidMask();
  const Lumen lumen = *DetectLumen(fx.gray[0], mask, LumenOptions{});
  for (auto _ : state) benchmark::DoNotOptimize(ExtractFoldContours(fx.gray[0], mask, lumen, ContourOptions{}));
}

void BM_Depth(benchmark::State& state) {
  SingleThread();
  const Fixture& fx = GetFixture(state.range(0), state.range(1));
  const cv::Mat mask = fx.camera.ValidMask();
  const Lumen lumen = *DetectLumen(fx.gray[0], mask, LumenOptions{});
  const auto contours = *ExtractFoldContours(fx.gray[0], mask, lumen, ContourOptions{});
  DepthOptions opt;
  opt.model = state.range(2) == 0 ? DepthModel::kNearLight : DepthModel::kPaper;
  for (auto _ : state) {
    for (const auto& c : contours) {
      const ContourRays rays = BackProject(fx.camera, c.points_px);
      benchmark::DoNotOptimize(EstimateDepth(fx.gray[0], mask, c.points_px, rays, lumen.centre_px, c.closed, {}, opt));
    }
  }
}

void BM_Flow(benchmark::State& state) {
  SingleThread();
  const Fixture& fx = GetFixture(state.range(0), state.range(1));
  FlowWorkspace workspace;  // reused, as a session does
  for (auto _ : state)
    benchmark::DoNotOptimize(ComputeFlow(fx.gray[0], fx.gray[kFrames - 1], FlowOptions{}, cv::Mat(), &workspace));
}

// Whole frames: one iteration is one frame of a session over the fixture's frames (a new
// session, untimed, every kFrames frames, so every kFrames-th frame is a reference), so the
// benchmark's Time and CPU columns are the time per frame and items_per_second the frames per
// second.
void BM_Frame(benchmark::State& state) {
  SingleThread();
  const Fixture& fx = GetFixture(state.range(0), state.range(1));
  const char* pipeline = state.range(2) == 0 ? "bam" : "single-frame";
  std::unique_ptr<Reconstructor> rec;
  std::map<std::string, double> stage_ms;
  int i = kFrames;
  for (auto _ : state) {
    if (i == kFrames) {
      state.PauseTiming();
      auto made = MakeReconstructor(pipeline, fx.camera, LightCalibration{}, PipelineOptions{});
      if (!made.ok()) {
        state.SkipWithError(std::string(made.status().message()).c_str());
        break;
      }
      rec = *std::move(made);  // the previous session is freed here, untimed
      i = 0;
      state.ResumeTiming();
    }
    auto result = rec->ProcessFrame({fx.frames[i], i, i * 0.2});
    if (result.ok())
      for (const auto& t : result->timings) stage_ms[t.stage] += t.ms;
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
  // Each stage's mean wall time per frame, ms (a stage that runs twice in a frame counts twice).
  for (const auto& [stage, ms] : stage_ms)
    state.counters[stage + "_ms"] = benchmark::Counter(ms / std::max<int64_t>(1, state.iterations()));
}

#define SIZES Args({320, 320})->Args({960, 720})
BENCHMARK(BM_Lumen)->SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(BM_LumenWithPrior)->SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Contours)->SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Depth)->Args({320, 320, 0})->Args({320, 320, 1})->Args({960, 720, 0})->Args({960, 720, 1})->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Flow)->SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Frame)->Args({320, 320, 0})->Args({320, 320, 1})->Args({960, 720, 0})->Args({960, 720, 1})->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace haustra

BENCHMARK_MAIN();
