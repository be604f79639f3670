// The session model's cost over a long session (issues 15 and 17): a capsule passing down
// 1.5 m of straight tube with a fold every 25 mm, however many frames the session has, going
// to and fro by 30 mm every 400 frames on its way; each frame observes the folds 20-150 mm
// ahead under labels that change every 40 frames (a reference switch gives the same folds new
// labels: the worst case for the map), and the GetModel chunks of the model (the trajectory
// strided to Limits::max_model_trajectory_points' default). The model should grow with the
// colon seen: the same for 1,000 frames as for 100,000.
//   model_bench [--benchmark_min_time=0.01]   (a build target; run by hand)
// Counters: live labels, retired rings, kept observations, model rings, chunk bytes.
// BM_GetModelWhileStreaming: a frame added before each call. BM_GetModelRevisits: the same as
// BM_GetModel over a pass played to and fro with a drifting pose.
#include <algorithm>
#include <cmath>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/pipeline/fusion.h"
#include "proto/convert/convert.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kColonMm = 1500.0;
constexpr double kToAndFroMm = 30.0;
constexpr double kToAndFroFrames = 400.0;
constexpr double kFoldSpacingMm = 25.0;
constexpr double kFoldRadiusMm = 18.0;
constexpr int kFramesPerReference = 40;
constexpr int64_t kMaxTrajectoryPoints = 20000;  // server::Limits' default

FoldObservation Observe(int64_t frame, double camera_z_mm, double fold_z_mm,
                        double radius_mm = kFoldRadiusMm) {
  FoldObservation o;
  o.frame_index = frame;
  o.closed = true;
  o.camera_centre_world = Eigen::Vector3d(0.0, 0.0, camera_z_mm);
  // A little noise that differs per frame and azimuth, as the brightness depth's.
  for (int i = 0; i < 120; ++i) {
    const double az = 2 * kPi * i / 120;
    const double wobble = 0.2 * std::sin(7.0 * az + 0.37 * frame);
    o.points_world_mm.emplace_back((radius_mm + wobble) * std::cos(az),
                                   (radius_mm + wobble) * std::sin(az), fold_z_mm + wobble);
  }
  return o;
}

struct Session {
  FoldMap folds{FusionOptions{}};
  ReconstructionModel model;
};

// Frame k of a session of `frames` frames.
void AddFrame(int64_t k, int64_t frames, Session* s) {
  const double z = kColonMm * static_cast<double>(k) / static_cast<double>(frames) +
                   kToAndFroMm * std::sin(2 * kPi * static_cast<double>(k) / kToAndFroFrames);
  const int reference = static_cast<int>(k / kFramesPerReference);
  for (int f = std::max(0, static_cast<int>(std::ceil((z + 20.0) / kFoldSpacingMm)));
       f * kFoldSpacingMm <= z + 150.0; ++f) {
    s->folds.Add(reference * 1000 + f, Observe(k, z, f * kFoldSpacingMm));
  }
  s->model.trajectory.push_back(
      {k, k * 0.2, Eigen::Isometry3d(Eigen::Translation3d(0.0, 0.0, z))});
  s->folds.EndFrame(static_cast<size_t>(k + 1));
}

void Run(int64_t frames, Session* s) {
  for (int64_t k = 0; k < frames; ++k) AddFrame(k, frames, s);
}

// The session's frames, then Rings() and ToChunks timed: what GetModel costs.
void BM_GetModel(benchmark::State& state) {
  const int64_t frames = state.range(0);
  Session s;
  Run(frames, &s);
  size_t bytes = 0, rings = 0;
  for (auto _ : state) {
    s.model.folds = s.folds.Rings(static_cast<size_t>(frames));
    const convert::ModelChunks chunks =
        convert::ToChunks(s.model, "bench", frames, 1 << 20, kMaxTrajectoryPoints);
    bytes = 0;
    for (const v1::ModelChunk* c : chunks.chunks) bytes += c->ByteSizeLong();
    rings = s.model.folds.size();
    benchmark::DoNotOptimize(bytes);
  }
  state.counters["live_labels"] = static_cast<double>(s.folds.live_labels());
  state.counters["retired_rings"] = static_cast<double>(s.folds.retired_rings());
  state.counters["kept_observations"] = static_cast<double>(s.folds.kept_observations());
  state.counters["model_rings"] = static_cast<double>(rings);
  state.counters["chunk_bytes"] = static_cast<double>(bytes);
}

// GetModel while the session streams: one more frame before each call (not timed), so the
// labels in view have a new observation each time and the live labels out of view do not.
void BM_GetModelWhileStreaming(benchmark::State& state) {
  const int64_t frames = state.range(0);
  Session s;
  Run(frames, &s);
  int64_t k = frames;
  for (auto _ : state) {
    state.PauseTiming();
    AddFrame(k, frames, &s);
    ++k;
    state.ResumeTiming();
    s.model.folds = s.folds.Rings(static_cast<size_t>(k));
    const convert::ModelChunks chunks =
        convert::ToChunks(s.model, "bench", k, 1 << 20, kMaxTrajectoryPoints);
    benchmark::DoNotOptimize(chunks.chunks.size());
  }
  state.counters["live_labels"] = static_cast<double>(s.folds.live_labels());
}

// ToChunks alone, on the 100,000-frame session's model (its trajectory strided to the limit).
void BM_ToChunks(benchmark::State& state) {
  Session s;
  Run(state.range(0), &s);
  s.model.folds = s.folds.Rings(static_cast<size_t>(state.range(0)));
  for (auto _ : state) {
    const auto chunks =
        convert::ToChunks(s.model, "bench", state.range(0), 1 << 20, kMaxTrajectoryPoints);
    benchmark::DoNotOptimize(chunks.chunks.size());
  }
}

// A capsule going to and fro over the same 120 mm (a 2,000-frame pass, played again and again)
// while its pose drifts by up to 48 mm (two slow sines) and each pass's depth scale errs by up to
// 25 %: each pass sees the same folds placed a little elsewhere and a little larger or smaller,
// so the model holds several rings near each fold, as the phantom pass played for 100,000 frames
// did (191 rings). The doubled-ring tests then compare many close rings.
void RunRevisits(int64_t frames, Session* s) {
  constexpr double kPassMm = 120.0, kPassFrames = 2000.0, kRevisitSpacingMm = 22.0;
  for (int64_t k = 0; k < frames; ++k) {
    const double phase = static_cast<double>(k) / kPassFrames;
    const double z = kPassMm * 0.5 * (1.0 - std::cos(2 * kPi * phase));
    const double drift = 40.0 * std::sin(2 * kPi * static_cast<double>(k) / 30000.0) +
                         8.0 * std::sin(2 * kPi * static_cast<double>(k) / 7000.0);
    const double scale = 1.0 + 0.25 * std::sin(1.7 * std::floor(phase));
    const int reference = static_cast<int>(k / kFramesPerReference);
    for (int f = std::max(0, static_cast<int>(std::ceil((z + 20.0) / kRevisitSpacingMm)));
         f * kRevisitSpacingMm <= z + 150.0; ++f) {
      s->folds.Add(reference * 1000 + f,
                   Observe(k, z + drift, z + drift + scale * (f * kRevisitSpacingMm - z),
                           scale * kFoldRadiusMm));
    }
    s->model.trajectory.push_back(
        {k, k * 0.2, Eigen::Isometry3d(Eigen::Translation3d(0.0, 0.0, z + drift))});
    s->folds.EndFrame(static_cast<size_t>(k + 1));
  }
}

void BM_GetModelRevisits(benchmark::State& state) {
  const int64_t frames = state.range(0);
  Session s;
  RunRevisits(frames, &s);
  size_t rings = 0;
  for (auto _ : state) {
    s.model.folds = s.folds.Rings(static_cast<size_t>(frames));
    const convert::ModelChunks chunks =
        convert::ToChunks(s.model, "bench", frames, 1 << 20, kMaxTrajectoryPoints);
    rings = s.model.folds.size();
    benchmark::DoNotOptimize(chunks.chunks.size());
  }
  state.counters["retired_rings"] = static_cast<double>(s.folds.retired_rings());
  state.counters["model_rings"] = static_cast<double>(rings);
}

// The per-frame cost of the map (Add and EndFrame, retirements included) over a session.
void BM_FoldMapFrames(benchmark::State& state) {
  for (auto _ : state) {
    Session s;
    Run(state.range(0), &s);
    benchmark::DoNotOptimize(s.folds.retired_rings());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

BENCHMARK(BM_GetModel)->Arg(1000)->Arg(100000)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_GetModelWhileStreaming)->Arg(100000)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK(BM_ToChunks)->Arg(100000)->Unit(benchmark::kMillisecond)->Iterations(20);
BENCHMARK(BM_GetModelRevisits)->Arg(100000)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_FoldMapFrames)->Arg(1000)->Arg(10000)->Unit(benchmark::kMillisecond)->Iterations(1);

}  // namespace
}  // namespace haustra

BENCHMARK_MAIN();
