// haustra bench (N concurrent sessions replaying a phantom sequence at a capsule's pace) and
// haustra health (gRPC health check for containers).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/net_client.h"
#include "client/net_commands.h"
#include "core/io/sequence_reader.h"
#include "core/synth/render_sequence.h"

namespace haustra::client {
namespace {

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double rank = std::ceil(p / 100.0 * static_cast<double>(v.size()));
  const size_t k = static_cast<size_t>(std::clamp(rank, 1.0, static_cast<double>(v.size()))) - 1;
  return v[k];
}

absl::StatusOr<std::string> ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot read"));
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

}  // namespace

int RunBench(const BenchArgs& args) {
  if (args.sessions < 1 || args.frames < 1 || args.fps < 0) {
    std::cerr << "haustra bench: --sessions and --frames must be >= 1, --fps >= 0\n";
    return 2;
  }
  std::string dir = args.sequence;
  std::string temp_dir;
  if (dir.empty()) {
    char pattern[] = "/tmp/haustra-bench-XXXXXX";
    if (mkdtemp(pattern) == nullptr) {
      std::cerr << "haustra bench: cannot create a temporary folder\n";
      return 1;
    }
    temp_dir = pattern;
    dir = temp_dir + "/phantom";
    synth::SynthOptions options;
    options.width_px = args.width_px;
    options.height_px = args.height_px;
    options.trajectory.num_frames = args.frames;
    options.write_depth = false;
    std::fprintf(stderr, "rendering a %d x %d phantom sequence of %d frames...\n", args.width_px,
                 args.height_px, args.frames);
    absl::StatusOr<synth::SynthSummary> summary = synth::RenderSequence(options, dir);
    if (!summary.ok()) {
      std::cerr << "haustra bench: rendering the phantom: " << summary.status().message() << "\n";
      return 1;
    }
  }
  absl::StatusOr<io::Sequence> seq = io::ReadSequence(dir);
  if (!seq.ok()) {
    std::cerr << "haustra bench: " << seq.status().message() << "\n";
    return 2;
  }
  const int frames = std::min<int>(args.frames, static_cast<int>(seq->frames.size()));
  std::vector<EncodedFrame> encoded;
  for (int i = 0; i < frames; ++i) {
    absl::StatusOr<std::string> bytes = ReadBytes(seq->dir + "/" + seq->frames[i].file);
    if (!bytes.ok()) {
      std::cerr << "haustra bench: " << bytes.status().message() << "\n";
      return 1;
    }
    encoded.push_back({*std::move(bytes), i, seq->frames[i].timestamp_s});
  }
  if (!temp_dir.empty()) {
    std::filesystem::remove_all(temp_dir);
    if (args.settle_s > 0.0) {
      std::fprintf(stderr, "waiting %.1f s for the render's CPU to leave the server's admission...\n",
                   args.settle_s);
      std::this_thread::sleep_for(std::chrono::duration<double>(args.settle_s));
    }
  }

  absl::StatusOr<std::unique_ptr<v1::Reconstruction::Stub>> stub =
      ConnectReconstruction(args.server, args.security);
  if (!stub.ok()) {
    std::cerr << "haustra bench: " << stub.status().message() << "\n";
    return 2;
  }
  absl::StatusOr<v1::SessionConfig> config =
      MakeSessionConfig(seq->camera, seq->light, args.pipeline, "", "bench");
  if (!config.ok()) {
    std::cerr << "haustra bench: " << config.status().message() << "\n";
    return 2;
  }

  std::vector<StreamResult> results(args.sessions);
  std::vector<std::thread> threads;
  const auto start = std::chrono::steady_clock::now();
  StreamOptions options;
  options.fps = args.fps;
  options.reopen_refused_session = false;  // a refused session is counted, not retried
  for (int s = 0; s < args.sessions; ++s) {
    threads.emplace_back([&, s] {
      if (args.phase == "spread" && args.fps > 0.0) {
        std::this_thread::sleep_for(std::chrono::duration<double>(s / (args.sessions * args.fps)));
      }
      results[s] = StreamSession(
          stub->get(), *config, frames,
          [&](int i) -> absl::StatusOr<EncodedFrame> { return encoded[i]; }, options);
      CloseSession(stub->get(), results[s].session_id).IgnoreError();
    });
  }
  for (std::thread& t : threads) t.join();
  const double elapsed_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  std::vector<double> latencies;
  int64_t updates = 0, failed = 0, missing = 0, stream_errors = 0, refused = 0;
  std::map<std::string, double> stage_ms;
  for (int s = 0; s < args.sessions; ++s) {
    const StreamResult& r = results[s];
    if (r.updates.empty() && RefusedAtCapacity(r.status)) {
      ++refused;  // admission control: not a failure of the admitted sessions
      continue;
    }
    if (!r.status.ok()) {
      ++stream_errors;
      std::fprintf(stderr, "session %d (%s): stream ended with %d: %s\n", s, r.session_id.c_str(),
                   static_cast<int>(r.status.error_code()), r.status.error_message().c_str());
    }
    latencies.insert(latencies.end(), r.latency_ms.begin(), r.latency_ms.end());
    updates += static_cast<int64_t>(r.updates.size());
    std::vector<bool> seen(frames, false);
    for (const v1::FrameUpdate& u : r.updates) {
      if (u.status() == v1::FRAME_STATUS_ERROR) ++failed;
      if (u.index() >= 0 && u.index() < frames) seen[u.index()] = true;
      for (const v1::StageTiming& t : u.timings()) stage_ms[t.stage()] += t.ms();
    }
    missing += std::count(seen.begin(), seen.end(), false);
  }
  std::printf("bench: %d sessions (%lld admitted, %lld refused at capacity) x %d frames (%d x %d) "
              "at %s, %s starts, via %s\n",
              args.sessions, static_cast<long long>(args.sessions - refused),
              static_cast<long long>(refused), frames, seq->camera.width_px(), seq->camera.height_px(),
              args.fps > 0 ? absl::StrCat(args.fps, " fps").c_str() : "full speed",
              args.phase.c_str(), args.server.c_str());
  std::printf("latency ms: p50 %.1f  p95 %.1f  p99 %.1f  max %.1f\n", Percentile(latencies, 50),
              Percentile(latencies, 95), Percentile(latencies, 99),
              latencies.empty() ? 0.0 : *std::max_element(latencies.begin(), latencies.end()));
  std::printf("server ms per frame:");
  for (const auto& [stage, ms] : stage_ms) {
    std::printf(" %s %.2f", stage.c_str(), updates > 0 ? ms / updates : 0.0);
  }
  std::printf("\nthroughput: %.1f frames/s over %.1f s\n", elapsed_s > 0 ? updates / elapsed_s : 0.0,
              elapsed_s);
  const bool ok = failed == 0 && missing == 0 && stream_errors == 0;
  std::printf("bench %s: sessions=%d fps=%g frames=%d phase=%s updates=%lld p50_ms=%.1f "
              "p95_ms=%.1f p99_ms=%.1f frames_per_s=%.1f failed=%lld missing=%lld "
              "stream_errors=%lld refused=%lld\n",
              ok ? "OK" : "FAILED", args.sessions, args.fps, frames, args.phase.c_str(),
              static_cast<long long>(updates), Percentile(latencies, 50),
              Percentile(latencies, 95), Percentile(latencies, 99),
              elapsed_s > 0 ? updates / elapsed_s : 0.0, static_cast<long long>(failed),
              static_cast<long long>(missing), static_cast<long long>(stream_errors),
              static_cast<long long>(refused));
  return ok ? 0 : 1;
}

int RunHealth(const HealthArgs& args) {
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
      CreateChannel(args.server, WithEnvironmentFallbacks(args.security));
  if (!channel.ok()) {
    std::cerr << "haustra health: " << channel.status().message() << "\n";
    return 2;
  }
  absl::StatusOr<bool> serving = IsServing(*channel, args.service, args.timeout_s);
  if (!serving.ok()) {
    std::cerr << "haustra health: " << args.server << ": " << serving.status().message() << "\n";
    return 2;
  }
  std::printf("%s\n", *serving ? "SERVING" : "NOT_SERVING");
  return *serving ? 0 : 1;
}

}  // namespace haustra::client
