// Step 1 of Xu et al.'s BAM (Sec. 2.1, Eq. 1-2): the lumen, the dark far end of the colon.
//
// The Gaussian-smoothed image is cut into n x n cells; neighbouring cells whose centre grays
// differ by at most eps (Eq. 1) are merged into regions (union-find over the grid). A region
// is a lumen candidate when
//   - its area is within [min_area_fraction, max_area_fraction] of the valid image,
//   - its normalised structure factor (Eq. 2) is at most f_th:
//       F_norm = var_i(||p - p_i||) / mean_i(||p - p_i||)^2
//     over the points p_i of the region's outer contour, p = the region's centroid. The paper's
//     F (Eq. 2) has units of px^2 / area; dividing the spread of the contour distances by their
//     squared mean makes it dimensionless (0 for a disk, ~0.05 for a 2:1 ellipse), so one
//     threshold serves every resolution;
//   - it passes the "hole" test. We read the paper's "regions ... with no holes are rejected"
//     as: the lumen is a hole in the tissue, i.e. a dark region enclosed by brighter tissue.
//     Concretely, at most max_open_outline_fraction of the region's outline may lie on the
//     image border or on invalid (masked) pixels, and the cells just outside the rest of its
//     outline must be brighter than the region by at least min_contrast_gray on average.
//     Holes *inside* the region (a specular highlight in the lumen) are filled, not rejected.
// The lumen is the remaining candidate of least mean gray. Its outline is then refined at
// pixel level: the dark pixels (below the midpoint of the region's and its surround's gray)
// connected to the region's darkest cell, inside the region dilated by one cell.
//
// Practicalities: the analysis runs on the image area-downsampled by an integer factor (cells
// of at least min_working_cell_px), so its cost hardly grows with resolution and the outline
// is quantised to that factor (2 px at 320 x 320, 4 px at 960 x 720; the centre is
// sub-pixel). A cell is valid when its centre and its four corners are valid pixels; invalid
// pixels take the mean valid gray before smoothing so the black fisheye corners do not bleed
// into the tissue around them. Specular highlights are small bright regions: never dark
// enough to be the lumen, and filled when inside it. A black, saturated or uniform frame is
// one region touching the border (or none of the contrast the hole test asks for).
//
// Pure function of its inputs (no randomness, no state): the same frame gives the same lumen.
#pragma once

#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pipeline/types.h"

namespace haustra {

struct LumenOptions {
  // Side of the n x n grid cells, px of the input image. 0 = auto: the shorter image side / 40
  // (8 px at 320 x 320, 18 px at 960 x 720), at least 3 px.
  double cell_px = 0.0;
  // Eq. 1: neighbouring cells merge when their centre grays (smoothed image) differ by at most
  // this, gray levels (0..255).
  double eps_gray = 8.0;
  // Largest gray range (max - min of the cell grays) a region may span, gray levels; 0 = no
  // limit (the paper literally). Eq. 1 alone is single-linkage: a smooth brightness ramp
  // (vignetting, the wall receding into the lumen) chains every cell into one region. Pairs are
  // merged in order of increasing gray difference, so a region grows from its most uniform core.
  double max_region_range_gray = 48.0;
  // Eq. 2: largest normalised structure factor F_norm (dimensionless, see above).
  double f_th = 0.08;
  // Gaussian smoothing sigma, px of the input image. 0 = auto: cell / 3.
  double gaussian_sigma_px = 0.0;
  // Candidate area bounds, fractions of the valid image area.
  double min_area_fraction = 0.002;
  double max_area_fraction = 0.35;
  // Hole test: largest fraction of the region's outline on the image border or invalid pixels.
  double max_open_outline_fraction = 0.3;
  // Hole test: least (mean gray of the cells around the region) - (region's mean gray), gray
  // levels.
  double min_contrast_gray = 12.0;
  // A lumen is dark: regions whose mean gray exceeds this are never the lumen, gray levels.
  double max_lumen_gray = 160.0;
  // Refine the grid region's outline at pixel level (see above).
  bool refine_outline = true;
  // Centre = centroid of the outline weighted by (t - gray), t the dark / bright midpoint, so
  // the darkest (farthest) part of the region pulls it: the far axis of a bent tube or a
  // lumen region that takes in the shadows of the nearest folds. false = plain centroid.
  bool darkness_weighted_centre = true;
  // The analysis runs on the image area-downsampled by an integer factor so that cells are at
  // least this many (working) px wide, px. Larger = more accurate and slower; 0 = never
  // downsample. The result is in the input image's pixels either way.
  double min_working_cell_px = 4.0;

  absl::Status Validate() const;
};

// Diagnostics of one DetectLumen call (for tests and tuning).
struct LumenSummary {
  int grid_cols = 0;
  int grid_rows = 0;
  int regions = 0;     // regions after merging (valid cells only)
  int candidates = 0;  // regions within the area bounds
  int accepted = 0;    // candidates that passed F and the hole test while darker than the
                       // best so far (brighter ones are skipped before these tests)
  double cell_px = 0.0;
  double sigma_px = 0.0;
};

// gray: CV_8UC1. valid_mask: CV_8UC1 of the same size, nonzero = valid pixel (empty = all
// valid). Returns Lumen.found = false (no error) when there is no lumen: a wall, a black,
// saturated or uniform frame. Errors only for unusable input (wrong type or size, empty).
absl::StatusOr<Lumen> DetectLumen(const cv::Mat& gray, const cv::Mat& valid_mask,
                                  const LumenOptions& options);
// The same, also filling *summary (may be null).
absl::StatusOr<Lumen> DetectLumen(const cv::Mat& gray, const cv::Mat& valid_mask,
                                  const LumenOptions& options, LumenSummary* summary);

}  // namespace haustra
