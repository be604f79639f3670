// haustra eval SEQ [--pipeline bam|single-frame] [--out DIR] [--depth-model near_light|paper]
//                  [--light auto|ignore] [--quiet]
// Runs the core over a sequence folder offline and writes trajectory.tum, folds.json and
// frames.jsonl (client/results_writer.h) into DIR (default ./haustra-out/<sequence folder name>).
// Then scores the written files with core/eval: report.json in DIR and the paper-style tables
// on stdout. Without gt/ only the front end (lumen found, posed, frame time) is scored.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>
#include <opencv2/core/utility.hpp>

#include "client/commands.h"
#include "client/results_writer.h"
#include "core/common/heap.h"
#include "core/io/sequence_reader.h"
#include "core/pipeline/pipelines.h"

namespace haustra::cli {
namespace {

struct EvalArgs {
  std::string sequence;
  std::string pipeline = "bam";
  std::string out;
  std::string depth_model = "near_light";
  std::string light = "auto";
  uint64_t seed = 1;
  // OpenCV's threads for the run (0 = OpenCV's default, every core): 1, as the server's workers
  // run (its --opencv-threads), so the frame times in report.json are one thread's.
  int opencv_threads = 1;
  // Freed heap memory kept for reuse, MiB (RetainFreedHeap; 0 = glibc's defaults): the server's
  // default (its --malloc-retain-mib), so that the frame times do not include the page faults
  // of memory the server would not have handed back.
  int malloc_retain_mib = kDefaultMallocRetainMib;
  bool quiet = false;
};

int RunEval(const EvalArgs& args) {
  if (args.opencv_threads > 0) cv::setNumThreads(args.opencv_threads);
  RetainFreedHeap(args.malloc_retain_mib);
  auto seq = io::ReadSequence(args.sequence);
  if (!seq.ok()) {
    std::cerr << "haustra eval: " << seq.status() << "\n";
    return 1;
  }
  std::string out = args.out;
  if (out.empty()) {
    std::string name = std::filesystem::path(args.sequence).lexically_normal().filename().string();
    if (name.empty() || name == ".") name = std::filesystem::path(args.sequence).lexically_normal().parent_path().filename().string();
    out = "haustra-out/" + name;
  }
  // With light.yaml the near-light depth is metric. Eq. 7's C is a different constant (the
  // calibration does not give it), so the paper model always works in relative units.
  LightCalibration light;
  if (args.light == "auto" && seq->light && args.depth_model == "near_light") light = *seq->light;
  PipelineOptions options;
  options.depth_model = args.depth_model;
  options.seed = args.seed;
  auto reconstructor = MakeReconstructor(args.pipeline, seq->camera, light, options);
  if (!reconstructor.ok()) {
    std::cerr << "haustra eval: " << reconstructor.status() << "\n";
    return 1;
  }
  auto writer = client::ResultsWriter::Open(out);
  if (!writer.ok()) {
    std::cerr << "haustra eval: " << writer.status() << "\n";
    return 1;
  }
  std::map<std::string, double> stage_ms;
  std::map<std::string, int> statuses;
  const int n = static_cast<int>(seq->frames.size());
  for (int i = 0; i < n; ++i) {
    auto image = io::ReadFrame(*seq, i);
    if (!image.ok()) {
      std::cerr << "haustra eval: " << image.status() << "\n";
      return 1;
    }
    FrameInput frame{*image, i, seq->frames[i].timestamp_s};
    auto result = (*reconstructor)->ProcessFrame(frame);
    if (!result.ok()) {
      std::cerr << "haustra eval: frame " << i << ": " << result.status() << "\n";
      return 1;
    }
    for (const auto& t : result->timings) stage_ms[t.stage] += t.ms;
    ++statuses[std::string(FrameStatusName(result->status))];
    if (auto s = (*writer)->WriteFrame(*result); !s.ok()) {
      std::cerr << "haustra eval: " << s << "\n";
      return 1;
    }
  }
  const auto model_start = std::chrono::steady_clock::now();
  const ReconstructionModel model = (*reconstructor)->Model();
  const double model_ms = std::chrono::duration<double, std::milli>(
                              std::chrono::steady_clock::now() - model_start).count();
  if (auto s = (*writer)->Finish(model); !s.ok()) {
    std::cerr << "haustra eval: " << s << "\n";
    return 1;
  }
  if (!args.quiet) {
    std::printf("%s: %d frames, pipeline %s, depth %s, scale %s, %zu poses, %zu folds -> %s\n",
                seq->info.name.empty() ? args.sequence.c_str() : seq->info.name.c_str(), n,
                args.pipeline.c_str(), args.depth_model.c_str(),
                model.metric_scale ? "metric" : "relative", model.trajectory.size(),
                model.folds.size(), out.c_str());
    std::printf("frame status:");
    for (const auto& [k, v] : statuses) std::printf(" %s %d", k.c_str(), v);
    std::printf("\nmodel (as GetModel builds it): %.1f ms", model_ms);
    std::printf("\nms per frame:");
    for (const auto& [k, v] : stage_ms) std::printf(" %s %.2f", k.c_str(), n > 0 ? v / n : 0.0);
    std::printf("\n");
  }
  // Score the files as written (what an outside checker would read).
  absl::StatusOr<std::string> tables = client::ScoreResults(*seq, **writer);
  if (!tables.ok()) {
    std::cerr << "haustra eval: " << tables.status() << "\n";
    return 1;
  }
  std::printf("%s", tables->c_str());
  return 0;
}

}  // namespace

void AddEvalCommand(CLI::App& app) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* cmd = app.add_subcommand("eval", "run the core over a sequence folder offline and score it");
  cmd->add_option("sequence", args->sequence, "sequence folder")->required();
  cmd->add_option("--pipeline", args->pipeline, "pipeline: bam or single-frame")
      ->check(CLI::IsMember({"bam", "single-frame"}));
  cmd->add_option("--out", args->out, "output folder (default ./haustra-out/<sequence folder name>)");
  cmd->add_option("--depth-model", args->depth_model, "brightness depth model: near_light or paper")
      ->check(CLI::IsMember({"near_light", "paper"}));
  cmd->add_option("--light", args->light,
                  "auto: use light.yaml when present (metric near-light depth); ignore: relative scale")
      ->check(CLI::IsMember({"auto", "ignore"}));
  cmd->add_option("--seed", args->seed, "seed of the session's random number generator");
  cmd->add_option("--opencv-threads", args->opencv_threads,
                  "OpenCV's threads (0 = its default, every core); 1, as the server's workers, so the "
                  "frame times are one thread's")
      ->check(CLI::Range(0, 256));
  cmd->add_option("--malloc-retain-mib", args->malloc_retain_mib,
                  "MiB of freed heap kept for reuse rather than returned to the kernel (0: glibc's "
                  "default); the server's default, so the frame times are the server's")
      ->check(CLI::Range(0, 2047))
      ->capture_default_str();
  cmd->add_flag("--quiet", args->quiet, "print only the tables");
  cmd->callback([args] {
    const int rc = RunEval(*args);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace haustra::cli
