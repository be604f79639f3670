// Development tool: the lumen stage's choice on every frame of a sequence, with the terms of its
// score (lumen.h), to see why a frame's lumen is found, missed or misplaced.
//   lumen_probe SEQUENCE_DIR [key=value...]
// LumenOptions keys: working_side, specular, smoothing, levels, max_quantile, min_area,
// max_area, band, min_solidity, min_aspect, min_score, core, prior_weight, prior_sigma; prior=0 runs
// every frame without the previous frame's lumen. Prints, per frame: found, centre (px), the
// distance to gt/lumen.csv's point where the sequence has one, area (% of the image),
// confidence and the terms, the candidates in the area bounds and those scored exactly.
// repeat=N times each frame (the fastest of N runs, ms).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include <opencv2/imgproc.hpp>

#include "core/common/heap.h"
#include "core/io/sequence_reader.h"
#include "core/pipeline/lumen.h"
#include "tests/bench/args.h"

int main(int argc, char** argv) {
  using haustra::bench::Arg;
  if (argc < 2) {
    std::fprintf(stderr, "usage: lumen_probe SEQUENCE_DIR [key=value...]\n");
    return 2;
  }
  auto seq = haustra::io::ReadSequence(argv[1]);
  if (!seq.ok()) {
    std::fprintf(stderr, "%s\n", std::string(seq.status().message()).c_str());
    return 1;
  }
  haustra::LumenOptions o;
  auto num = [&](const char* key, double def) { return std::stod(Arg(argc, argv, key, std::to_string(def))); };
  o.working_side_px = num("working_side", o.working_side_px);
  o.specular_size_fraction = num("specular", o.specular_size_fraction);
  o.smoothing_fraction = num("smoothing", o.smoothing_fraction);
  o.levels = static_cast<int>(num("levels", o.levels));
  o.max_level_quantile = num("max_quantile", o.max_level_quantile);
  o.min_area_fraction = num("min_area", o.min_area_fraction);
  o.max_area_fraction = num("max_area", o.max_area_fraction);
  o.band_fraction = num("band", o.band_fraction);
  o.min_solidity = num("min_solidity", o.min_solidity);
  o.min_aspect = num("min_aspect", o.min_aspect);
  o.min_score = num("min_score", o.min_score);
  o.core_fraction = num("core", o.core_fraction);
  o.prior_weight = num("prior_weight", o.prior_weight);
  o.prior_sigma_fraction = num("prior_sigma", o.prior_sigma_fraction);
  const bool use_prior = Arg(argc, argv, "prior", "1") != "0";
  // repeat=N: each frame's DetectLumen runs N times (the same prior), the fastest run's time
  // printed (ms, one thread).
  const int repeat = std::max(1, static_cast<int>(num("repeat", 1)));
  cv::setNumThreads(1);
  haustra::RetainFreedHeap(haustra::kDefaultMallocRetainMib);  // as the server and `haustra eval` run

  std::map<int, cv::Point2d> truth;
  std::ifstream csv(std::string(argv[1]) + "/gt/lumen.csv");
  for (std::string line; std::getline(csv, line);) {
    int index = 0, in_view = 0;
    double u = 0, v = 0;
    if (std::sscanf(line.c_str(), "%d,%lf,%lf,%d", &index, &u, &v, &in_view) == 4 && in_view)
      truth[index] = {u, v};
  }
  const cv::Mat mask = seq->camera.ValidMask();
  haustra::Lumen prior;
  int found = 0;
  for (int i = 0; i < static_cast<int>(seq->frames.size()); ++i) {
    auto image = haustra::io::ReadFrame(*seq, i);
    if (!image.ok()) continue;
    cv::Mat gray = *image;
    if (gray.channels() == 3) cv::cvtColor(gray, gray, cv::COLOR_BGR2GRAY);
    haustra::LumenSummary s;
    const haustra::Lumen frame_prior = prior;
    double best_ms = 1e9;
    absl::StatusOr<haustra::Lumen> lumen;
    for (int r = 0; r < repeat; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      lumen = haustra::DetectLumen(gray, mask, o, use_prior ? &frame_prior : nullptr, &s);
      best_ms = std::min(best_ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    if (!lumen.ok()) return 1;
    prior = *lumen;
    found += lumen->found;
    std::string dist = "-";
    if (lumen->found && truth.count(i)) {
      const cv::Point2d d = truth[i] - cv::Point2d(lumen->centre_px.x(), lumen->centre_px.y());
      dist = std::to_string(static_cast<int>(std::lround(std::hypot(d.x, d.y))));
    }
    std::printf("%3d %s (%6.1f %6.1f) d=%4s area %5.1f%% conf %.2f | best %.2f lvl %5.1f in %5.1f "
                "sur %5.1f med %5.1f con %.2f clo %.2f sol %.2f asp %.2f cand %d scored %d %.2f ms\n",
                i, lumen->found ? "L" : "-", lumen->centre_px.x(), lumen->centre_px.y(), dist.c_str(),
                100.0 * lumen->area_px / gray.total(), lumen->confidence, s.best_score, s.level_gray,
                s.inside_gray, s.surround_gray, s.median_gray, s.contrast, s.closed, s.solidity,
                s.aspect, s.candidates, s.scored, best_ms);
  }
  std::printf("found %d of %zu\n", found, seq->frames.size());
  return 0;
}
