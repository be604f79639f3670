// Step 1 of Xu et al.'s BAM (Sec. 2.1): the lumen, the dark far end of the colon.
//
// The paper finds it as a uniform region of the n x n grid (Eq. 1) with a small structure
// factor (Eq. 2) that is a "hole" in the tissue. That detector needs a uniform, round, closed
// lumen; on path-traced and real frames the far end is a dark basin that darkens towards its
// centre, three-lobed or elongated, cut by the image border, with specular highlights in it, and
// the grid regions split it or leak into the vignetted rim (docs/experiments.md has the
// figures). What a person sees is a stable dark basin, so we find that, over many thresholds
// (the maximally-stable-extremal-region idea of cv::MSER, with a contrast score instead of
// area stability because a lumen's area keeps growing with the threshold as the wall recedes):
//
// 1. Working image: the gray image area-downsampled so that its shorter side is about
//    working_side_px (the cost does not grow with resolution), specular highlights removed by a
//    gray opening (bright spots narrower than specular_size_fraction of the shorter side), then
//    smoothed by a Gaussian, normalised by the valid mask so that the fisheye's black corners do
//    not bleed into the tissue.
// 2. Levels: `levels` thresholds at quantiles of the valid smoothed gray, from
//    min_level_quantile to max_level_quantile. At each level, every 8-connected component of
//    the valid pixels at or below it whose area is within [min_area_fraction,
//    max_area_fraction] of the valid image is a candidate.
// 3. Score of a candidate, in [0, 1]:
//      contrast = (S - I) / S, I = the candidate's mean gray, S = the mean gray of the valid
//        pixels in a band around it (band_fraction of its equivalent radius wide): how much
//        darker than its surround it is (a ratio: near-light images darken as 1 / d^2, so the
//        same basin gives the same ratio at any exposure);
//      closed = 1 - (fraction of its outline on the image border or on invalid pixels): a lumen
//        cut by the border keeps the part of its outline that is in view; a dark band along the
//        border (vignetting, a wall receding sideways) is half open;
//      shape = min(1, solidity / min_solidity) min(1, aspect / min_aspect)^2, solidity = area /
//        convex hull area, aspect = minor / major axis (second moments): three-lobed and
//        obliquely seen lumens are solid and round enough, the thin dark crescent behind a fold
//        and the slit between two walls are not;
//      prior = 1 + prior_weight exp(-d^2 / (2 s^2)), d = the distance from the candidate's
//        centre to the previous frame's lumen, s = prior_sigma_fraction of the shorter side (a
//        tie-break between basins: at 2-6 frames/s the lumen can move far, so no hard gate);
//      score = contrast * closed * shape (the prior multiplies it for the choice only).
// 4. The lumen is the best-scoring candidate over all levels, if its score is at least
//    min_score; otherwise there is none (a wall, a black, saturated or uniform frame).
//    confidence = its score. Centre: the centroid of the candidate's darkest part (below min +
//    core_fraction (level - min)), weighted by (that gray - gray): the bottom of the basin,
//    the far axis of a bent tube.
//
// Pure function of its inputs (no randomness, no state): the same frame and prior give the same
// lumen.
#pragma once

#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pipeline/types.h"

namespace haustra {

struct LumenOptions {
  // Shorter side of the working image, px; the input is area-downsampled by an integer factor
  // to about this (never upsampled). Range [32, 1024].
  double working_side_px = 128.0;
  // Specular highlights narrower than this fraction of the shorter side are removed (gray
  // opening) before the levels. Range [0, 0.2]; 0 = keep them.
  double specular_size_fraction = 0.04;
  // Gaussian smoothing sigma, fraction of the shorter side. Range (0, 0.1].
  double smoothing_fraction = 0.012;
  // Number of threshold levels and the quantile range of the valid smoothed gray they span.
  // levels in [2, 256]; 0 <= min_level_quantile < max_level_quantile <= 1.
  int levels = 24;
  double min_level_quantile = 0.005;
  double max_level_quantile = 0.5;
  // Candidate area bounds, fractions of the valid image area. 0 <= min < max <= 1.
  double min_area_fraction = 0.002;
  double max_area_fraction = 0.45;
  // Width of the surround band, fraction of the candidate's equivalent radius (at least 2
  // working px). Range (0, 4].
  double band_fraction = 0.5;
  // Solidity below which a candidate's shape factor falls off (see above). Range [0, 1].
  double min_solidity = 0.6;
  // Axis ratio (minor / major axis of the second moments) below which the shape factor falls
  // off: a lumen seen obliquely is elongated, a dark cleft between two walls is a slit.
  // Range [0, 1].
  double min_aspect = 0.35;
  // The centre is the centroid of the lumen's darkest part: its pixels below min + this
  // fraction of (level - min), min its darkest gray. Range (0, 1]; 1 = the whole region.
  double core_fraction = 0.6;
  // Least score of a lumen (see above). Range [0, 1].
  double min_score = 0.25;
  // Weight and reach of the previous frame's lumen in the choice (see above). prior_weight
  // >= 0 (0 = ignore the prior); prior_sigma_fraction of the shorter side, > 0.
  double prior_weight = 0.5;
  double prior_sigma_fraction = 0.25;

  absl::Status Validate() const;
};

// Diagnostics of one DetectLumen call (for tests and tuning).
struct LumenSummary {
  int working_cols = 0;
  int working_rows = 0;
  int levels = 0;       // threshold levels tried
  int candidates = 0;   // components within the area bounds, over all levels
  int scored = 0;       // candidates whose estimated contrast could win, scored exactly
  double best_score = 0.0;  // the chosen lumen's score; 0 when none was found
  // The chosen lumen's terms (see above); all 0 when none was found.
  double level_gray = 0.0;
  double inside_gray = 0.0;
  double surround_gray = 0.0;
  double contrast = 0.0;
  double closed = 0.0;
  double solidity = 0.0;
  double aspect = 0.0;
  double median_gray = 0.0;  // of the valid smoothed working image
};

// gray: CV_8UC1. valid_mask: CV_8UC1 of the same size, nonzero = valid pixel (empty = all
// valid). prior: the previous frame's lumen (null or not found = none). Returns Lumen.found =
// false (no error) when there is no lumen: a wall, a black, saturated or uniform frame. Errors
// only for unusable input (wrong type or size, empty).
absl::StatusOr<Lumen> DetectLumen(const cv::Mat& gray, const cv::Mat& valid_mask,
                                  const LumenOptions& options, const Lumen* prior = nullptr,
                                  LumenSummary* summary = nullptr);

}  // namespace haustra
