#include "core/pipeline/lumen.h"

#include <algorithm>
#include <limits>
#include <cmath>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "absl/strings/str_cat.h"

namespace haustra {
namespace {

// Union-find over grid cells that also tracks each set's gray range.
class GrayUnionFind {
 public:
  explicit GrayUnionFind(const std::vector<float>& grays)
      : parent_(grays.size()), min_(grays), max_(grays) {
    std::iota(parent_.begin(), parent_.end(), 0);
  }
  int Find(int i) {
    while (parent_[i] != i) {
      parent_[i] = parent_[parent_[i]];
      i = parent_[i];
    }
    return i;
  }
  // Merges the sets of a and b unless the merged gray range would exceed max_range (<= 0 = no
  // limit).
  void Unite(int a, int b, double max_range) {
    a = Find(a);
    b = Find(b);
    if (a == b) return;
    const float lo = std::min(min_[a], min_[b]);
    const float hi = std::max(max_[a], max_[b]);
    if (max_range > 0.0 && hi - lo > max_range) return;
    if (b < a) std::swap(a, b);  // the smaller index is the root: deterministic
    parent_[b] = a;
    min_[a] = lo;
    max_[a] = hi;
  }

 private:
  std::vector<int> parent_;
  std::vector<float> min_;
  std::vector<float> max_;
};

struct Region {
  int root = -1;
  int cells = 0;
  double gray_sum = 0.0;
  double mean_gray = 0.0;
  int min_cell = -1;  // darkest cell
};

}  // namespace

absl::Status LumenOptions::Validate() const {
  if (!(cell_px >= 0.0) || (cell_px > 0.0 && cell_px < 2.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("cell_px must be 0 (auto) or >= 2, got ", cell_px));
  }
  if (!(eps_gray >= 0.0 && eps_gray <= 255.0)) {
    return absl::InvalidArgumentError(absl::StrCat("eps_gray must be in [0, 255], got ", eps_gray));
  }
  if (!(max_region_range_gray >= 0.0 && max_region_range_gray <= 255.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_region_range_gray must be in [0, 255], got ", max_region_range_gray));
  }
  if (!(f_th > 0.0 && std::isfinite(f_th))) {
    return absl::InvalidArgumentError(absl::StrCat("f_th must be positive, got ", f_th));
  }
  if (!(gaussian_sigma_px >= 0.0 && std::isfinite(gaussian_sigma_px))) {
    return absl::InvalidArgumentError(
        absl::StrCat("gaussian_sigma_px must be >= 0, got ", gaussian_sigma_px));
  }
  if (!(min_area_fraction >= 0.0 && max_area_fraction <= 1.0 &&
        min_area_fraction < max_area_fraction)) {
    return absl::InvalidArgumentError(
        absl::StrCat("need 0 <= min_area_fraction < max_area_fraction <= 1, got ",
                     min_area_fraction, ", ", max_area_fraction));
  }
  if (!(max_open_outline_fraction >= 0.0 && max_open_outline_fraction <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_open_outline_fraction must be in [0, 1], got ", max_open_outline_fraction));
  }
  if (!(min_contrast_gray >= 0.0 && min_contrast_gray <= 255.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("min_contrast_gray must be in [0, 255], got ", min_contrast_gray));
  }
  if (!(max_lumen_gray > 0.0 && max_lumen_gray <= 255.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_lumen_gray must be in (0, 255], got ", max_lumen_gray));
  }
  if (!(min_working_cell_px >= 0.0 && std::isfinite(min_working_cell_px))) {
    return absl::InvalidArgumentError(
        absl::StrCat("min_working_cell_px must be >= 0, got ", min_working_cell_px));
  }
  return absl::OkStatus();
}

namespace {

// The image the analysis runs on: the input area-downsampled by an integer factor.
struct WorkingImage {
  cv::Mat gray;    // CV_8UC1; invalid pixels hold the mean valid gray
  cv::Mat valid;   // CV_8UC1, 255 = valid pixel
  int factor = 1;  // downsampling factor (input px per working px, before rounding)
  double input_px_per_working_x = 1.0;
  double input_px_per_working_y = 1.0;

  // A working-image position (pixel centres at integers) in input pixels.
  Eigen::Vector2d ToInput(double x_working, double y_working) const {
    return Eigen::Vector2d((x_working + 0.5) * input_px_per_working_x - 0.5,
                           (y_working + 0.5) * input_px_per_working_y - 0.5);
  }
};

// Downsamples gray (and the valid mask) so that cells are at least min_working_cell_px wide,
// and fills the invalid pixels (the fisheye's black corners) with the mean valid gray so that
// they do not bleed a dark rim into the smoothed image. False when no lumen can be found: the
// working image is under 4 x 4 px or has no valid pixel.
bool MakeWorkingImage(const cv::Mat& gray, const cv::Mat& valid_mask, double cell_px,
                      double min_working_cell_px, WorkingImage* out) {
  WorkingImage& work = *out;
  if (min_working_cell_px > 0.0) {
    work.factor = std::max(1, static_cast<int>(std::floor(cell_px / min_working_cell_px)));
  }
  cv::Mat valid_full;
  bool all_valid = true;
  if (!valid_mask.empty()) {
    cv::compare(valid_mask, 0, valid_full, cv::CMP_NE);
    all_valid = cv::countNonZero(valid_full) == static_cast<int>(valid_full.total());
  }
  if (work.factor > 1) {
    const cv::Size size(gray.cols / work.factor, gray.rows / work.factor);
    cv::resize(gray, work.gray, size, 0, 0, cv::INTER_AREA);
    if (!all_valid) cv::resize(valid_full, work.valid, size, 0, 0, cv::INTER_NEAREST);
  } else {
    work.gray = gray;
    work.valid = valid_full;
  }
  if (work.gray.cols < 4 || work.gray.rows < 4) return false;
  if (all_valid) {
    work.valid = cv::Mat(work.gray.size(), CV_8UC1, cv::Scalar(255));
  } else {
    if (cv::countNonZero(work.valid) == 0) return false;
    const cv::Scalar fill = cv::mean(work.gray, work.valid);
    cv::Mat filled = work.gray.clone();
    filled.setTo(fill, work.valid == 0);
    work.gray = filled;
  }
  work.input_px_per_working_x = static_cast<double>(gray.cols) / work.gray.cols;
  work.input_px_per_working_y = static_cast<double>(gray.rows) / work.gray.rows;
  return true;
}

// The n x n grid of cells, centred in the working image, and the smoothed gray at each cell's
// centre. Cell i = row * cols + col.
struct CellGrid {
  int cols = 0;
  int rows = 0;
  double cell_px = 0.0;  // cell side, working px
  double x0_px = 0.0;    // left and top margin of the grid, working px
  double y0_px = 0.0;
  cv::Size image_size;         // of the working image
  std::vector<float> gray;     // smoothed gray at each cell's centre, 0..255
  std::vector<uint8_t> valid;  // 1 = the cell's centre and four corners are valid pixels
  int valid_cells = 0;

  int size() const { return cols * rows; }
  // The pixel at the centre of cell (col, row), working px.
  cv::Point Centre(int col, int row) const {
    return cv::Point(
        std::clamp(static_cast<int>(x0_px + (col + 0.5) * cell_px), 0, image_size.width - 1),
        std::clamp(static_cast<int>(y0_px + (row + 0.5) * cell_px), 0, image_size.height - 1));
  }
  // A rows x cols CV_8UC1 cell mask drawn as filled rectangles into a working-size mask.
  cv::Mat ToPixels(const cv::Mat& cells) const {
    cv::Mat px(image_size, CV_8UC1, cv::Scalar(0));
    for (int r = 0; r < rows; ++r) {
      for (int c = 0; c < cols; ++c) {
        if (!cells.at<uint8_t>(r, c)) continue;
        const cv::Point tl(static_cast<int>(std::floor(x0_px + c * cell_px)),
                           static_cast<int>(std::floor(y0_px + r * cell_px)));
        const cv::Point br(static_cast<int>(std::floor(x0_px + (c + 1) * cell_px)) - 1,
                           static_cast<int>(std::floor(y0_px + (r + 1) * cell_px)) - 1);
        cv::rectangle(px, tl, br, cv::Scalar(255), cv::FILLED);
      }
    }
    return px;
  }
};

// Lays the grid over the smoothed working image and samples each cell's centre gray and
// validity (its centre and four corners valid).
CellGrid SampleCells(const cv::Mat& smooth, const cv::Mat& valid, double cell_px) {
  CellGrid grid;
  grid.cell_px = cell_px;
  grid.image_size = smooth.size();
  grid.cols = static_cast<int>(std::floor(smooth.cols / cell_px));
  grid.rows = static_cast<int>(std::floor(smooth.rows / cell_px));
  if (grid.cols < 3 || grid.rows < 3) return grid;
  grid.x0_px = 0.5 * (smooth.cols - grid.cols * cell_px);
  grid.y0_px = 0.5 * (smooth.rows - grid.rows * cell_px);
  grid.gray.assign(grid.size(), 0.0f);
  grid.valid.assign(grid.size(), 0);
  for (int r = 0; r < grid.rows; ++r) {
    for (int c = 0; c < grid.cols; ++c) {
      const cv::Point centre = grid.Centre(c, r);
      const int i = r * grid.cols + c;
      const cv::Point tl(static_cast<int>(grid.x0_px + c * cell_px),
                         static_cast<int>(grid.y0_px + r * cell_px));
      const cv::Point br(
          std::min(smooth.cols - 1, static_cast<int>(grid.x0_px + (c + 1) * cell_px) - 1),
          std::min(smooth.rows - 1, static_cast<int>(grid.y0_px + (r + 1) * cell_px) - 1));
      grid.valid[i] = valid.at<uint8_t>(centre) && valid.at<uint8_t>(tl) && valid.at<uint8_t>(br) &&
                      valid.at<uint8_t>(tl.y, br.x) && valid.at<uint8_t>(br.y, tl.x);
      grid.gray[i] = smooth.at<uint8_t>(centre);
      grid.valid_cells += grid.valid[i];
    }
  }
  return grid;
}

// Eq. 1: merges 4-neighbouring valid cells whose grays differ by at most eps_gray, the most
// similar pairs first, a region's gray range capped at max_region_range_gray. Returns the
// regions (in order of their first cell) with their mean gray; region_of[i] = region of cell i,
// -1 for invalid cells.
std::vector<Region> MergeCells(const CellGrid& grid, double eps_gray, double max_region_range_gray,
                               std::vector<int>* region_of) {
  struct Pair {
    float gray_difference;
    int a, b;
  };
  std::vector<Pair> pairs;
  pairs.reserve(2 * grid.size());
  for (int r = 0; r < grid.rows; ++r) {
    for (int c = 0; c < grid.cols; ++c) {
      const int i = r * grid.cols + c;
      if (!grid.valid[i]) continue;
      if (c + 1 < grid.cols && grid.valid[i + 1]) {
        const float d = std::abs(grid.gray[i] - grid.gray[i + 1]);
        if (d <= eps_gray) pairs.push_back({d, i, i + 1});
      }
      if (r + 1 < grid.rows && grid.valid[i + grid.cols]) {
        const float d = std::abs(grid.gray[i] - grid.gray[i + grid.cols]);
        if (d <= eps_gray) pairs.push_back({d, i, i + grid.cols});
      }
    }
  }
  std::stable_sort(pairs.begin(), pairs.end(), [](const Pair& x, const Pair& y) {
    return x.gray_difference < y.gray_difference;
  });
  GrayUnionFind sets(grid.gray);
  for (const Pair& pair : pairs) sets.Unite(pair.a, pair.b, max_region_range_gray);

  region_of->assign(grid.size(), -1);
  std::vector<Region> regions;
  std::vector<int> root_to_region(grid.size(), -1);
  for (int i = 0; i < grid.size(); ++i) {
    if (!grid.valid[i]) continue;
    const int root = sets.Find(i);
    if (root_to_region[root] < 0) {
      root_to_region[root] = static_cast<int>(regions.size());
      regions.push_back(Region{root});
    }
    const int k = root_to_region[root];
    (*region_of)[i] = k;
    Region& region = regions[k];
    ++region.cells;
    region.gray_sum += grid.gray[i];
    if (region.min_cell < 0 || grid.gray[i] < grid.gray[region.min_cell]) region.min_cell = i;
  }
  for (Region& region : regions) region.mean_gray = region.gray_sum / region.cells;
  return regions;
}

// The hole test over region k's outline (4-neighbour cell edges): at most
// max_open_outline_fraction of it on the grid border or invalid cells, and the cells just
// outside the rest brighter than the region by min_contrast_gray on average. Fills *cells
// (rows x cols CV_8UC1, 255 = in the region) and *surround_gray (mean gray of the cells around).
bool PassesHoleTest(const CellGrid& grid, const std::vector<int>& region_of, int k,
                    const Region& region, const LumenOptions& options, cv::Mat* cells,
                    double* surround_gray) {
  *cells = cv::Mat(grid.rows, grid.cols, CV_8UC1, cv::Scalar(0));
  int open_edges = 0, closed_edges = 0;
  double surround_sum = 0.0;
  for (int i = 0; i < grid.size(); ++i) {
    if (region_of[i] != k) continue;
    const int r = i / grid.cols, c = i % grid.cols;
    cells->at<uint8_t>(r, c) = 255;
    const int dr[4] = {-1, 1, 0, 0}, dc[4] = {0, 0, -1, 1};
    for (int n = 0; n < 4; ++n) {
      const int rr = r + dr[n], cc = c + dc[n];
      const int j = rr * grid.cols + cc;
      if (rr < 0 || rr >= grid.rows || cc < 0 || cc >= grid.cols || !grid.valid[j]) {
        ++open_edges;
      } else if (region_of[j] != k) {
        ++closed_edges;
        surround_sum += grid.gray[j];
      }
    }
  }
  if (open_edges + closed_edges == 0 || closed_edges == 0) return false;
  if (static_cast<double>(open_edges) / (open_edges + closed_edges) >
      options.max_open_outline_fraction) {
    return false;
  }
  *surround_gray = surround_sum / closed_edges;
  return *surround_gray - region.mean_gray >= options.min_contrast_gray;
}

// The longest outer contour of a CV_8UC1 mask; empty when it has none.
std::vector<cv::Point> LongestOuterContour(const cv::Mat& mask) {
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  if (contours.empty()) return {};
  return *std::max_element(contours.begin(), contours.end(),
                           [](const auto& a, const auto& b) { return a.size() < b.size(); });
}

// Eq. 2, normalised (dimensionless): var(||p - p_i||) / mean(||p - p_i||)^2 over the points p_i
// of the region's outer contour (in cells), p its centroid; +inf when it has no contour.
double NormalisedStructureFactor(const cv::Mat& cells) {
  const std::vector<cv::Point> contour = LongestOuterContour(cells);
  if (contour.empty()) return std::numeric_limits<double>::infinity();
  const cv::Moments moments = cv::moments(contour);
  cv::Point2d centre;
  if (moments.m00 > 0.0) {
    centre = cv::Point2d(moments.m10 / moments.m00, moments.m01 / moments.m00);
  } else {
    for (const cv::Point& point : contour) centre += cv::Point2d(point);
    centre *= 1.0 / contour.size();
  }
  double distance_sum = 0.0, distance_sq_sum = 0.0;
  for (const cv::Point& point : contour) {
    const double d = std::hypot(point.x - centre.x, point.y - centre.y);
    distance_sum += d;
    distance_sq_sum += d * d;
  }
  const double n = static_cast<double>(contour.size());
  const double distance_mean = distance_sum / n;
  const double distance_var = std::max(0.0, distance_sq_sum / n - distance_mean * distance_mean);
  // A region of a few cells has a contour distance spread of about a cell from quantisation;
  // the +0.5 cell in the denominator keeps such small disks from failing.
  return distance_var / ((distance_mean + 0.5) * (distance_mean + 0.5));
}

// The lumen region chosen on the grid.
struct LumenRegion {
  int region = -1;             // index into the regions; -1 = none
  double surround_gray = 0.0;  // mean gray of the cells around it
  cv::Mat cells;               // rows x cols CV_8UC1, 255 = in the region
};

// The candidate of least mean gray: area within the bounds, dark enough, the hole test and the
// structure factor (Eq. 2). A region no darker than the best so far is skipped untested.
LumenRegion SelectLumenRegion(const CellGrid& grid, const std::vector<Region>& regions,
                              const std::vector<int>& region_of, const LumenOptions& options,
                              LumenSummary* summary) {
  LumenRegion best;
  for (int k = 0; k < static_cast<int>(regions.size()); ++k) {
    const Region& region = regions[k];
    const double area_fraction = static_cast<double>(region.cells) / grid.valid_cells;
    if (area_fraction < options.min_area_fraction || area_fraction > options.max_area_fraction ||
        region.cells < 4) {
      continue;
    }
    ++summary->candidates;
    if (region.mean_gray > options.max_lumen_gray) continue;
    if (best.region >= 0 && region.mean_gray >= regions[best.region].mean_gray) continue;
    cv::Mat cells;
    double surround_gray = 0.0;
    if (!PassesHoleTest(grid, region_of, k, region, options, &cells, &surround_gray)) continue;
    if (NormalisedStructureFactor(cells) > options.f_th) continue;
    ++summary->accepted;
    best = LumenRegion{k, surround_gray, cells};
  }
  return best;
}

// The pixel-level outline: the dark pixels (below dark_threshold_gray, the region's and its
// surround's gray midpoint) connected to the region's darkest cell, inside the region dilated by
// one cell. Empty when the darkest cell's centre is not dark.
std::vector<cv::Point> RefinedOutline(const CellGrid& grid, const cv::Mat& smooth,
                                      const cv::Mat& valid, const LumenRegion& lumen_region,
                                      const Region& region, double dark_threshold_gray) {
  cv::Mat grown;
  cv::dilate(lumen_region.cells, grown, cv::Mat(), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  for (int i = 0; i < grid.size(); ++i) {
    if (!grid.valid[i]) grown.at<uint8_t>(i / grid.cols, i % grid.cols) = 0;
  }
  cv::Mat allowed = grid.ToPixels(grown);
  cv::bitwise_and(allowed, valid, allowed);
  cv::Mat dark;
  cv::compare(smooth, dark_threshold_gray, dark, cv::CMP_LT);
  cv::bitwise_and(dark, allowed, dark);
  const cv::Point seed = grid.Centre(region.min_cell % grid.cols, region.min_cell / grid.cols);
  if (!dark.at<uint8_t>(seed)) return {};
  cv::Mat labels;
  cv::connectedComponents(dark, labels, 8, CV_32S);
  const cv::Mat component = labels == labels.at<int>(seed);
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(component, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  for (auto& contour : contours) {
    if (cv::pointPolygonTest(contour, seed, false) >= 0) return std::move(contour);
  }
  return {};
}

// Centre, area, mean gray and outline (input px) of the lumen inside `outline` (working px).
// Centre: the plain centroid, or (darkness_weighted_centre) the centroid weighted by
// dark_threshold_gray - gray, so that the darkest (farthest) part pulls it.
Lumen MeasureLumen(const WorkingImage& work, const cv::Mat& smooth,
                   const std::vector<cv::Point>& outline, double dark_threshold_gray,
                   const LumenOptions& options) {
  Lumen lumen;
  cv::Mat filled(work.gray.size(), CV_8UC1, cv::Scalar(0));
  cv::drawContours(filled, std::vector<std::vector<cv::Point>>{outline}, 0, cv::Scalar(255),
                   cv::FILLED);
  const cv::Moments moments = cv::moments(filled, true);
  if (moments.m00 <= 0.0) return lumen;
  lumen.found = true;
  lumen.centre_px = work.ToInput(moments.m10 / moments.m00, moments.m01 / moments.m00);
  if (options.darkness_weighted_centre) {
    cv::Mat weight;
    cv::subtract(cv::Scalar(dark_threshold_gray), smooth, weight, filled, CV_32F);
    cv::max(weight, 0.0, weight);
    weight.setTo(0, filled == 0);
    const cv::Moments weighted = cv::moments(weight, false);
    if (weighted.m00 > 0.0) {
      lumen.centre_px = work.ToInput(weighted.m10 / weighted.m00, weighted.m01 / weighted.m00);
    }
  }
  lumen.area_px = moments.m00 * work.input_px_per_working_x * work.input_px_per_working_y;
  lumen.mean_gray = cv::mean(smooth, filled)[0];
  lumen.outline_px.reserve(outline.size());
  for (const cv::Point& point : outline) lumen.outline_px.push_back(work.ToInput(point.x, point.y));
  return lumen;
}

}  // namespace

absl::StatusOr<Lumen> DetectLumen(const cv::Mat& gray, const cv::Mat& valid_mask,
                                  const LumenOptions& options) {
  return DetectLumen(gray, valid_mask, options, nullptr);
}

absl::StatusOr<Lumen> DetectLumen(const cv::Mat& gray, const cv::Mat& valid_mask,
                                  const LumenOptions& options, LumenSummary* summary) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (gray.empty() || gray.type() != CV_8UC1) {
    return absl::InvalidArgumentError("DetectLumen needs a non-empty CV_8UC1 image");
  }
  if (!valid_mask.empty() && (valid_mask.type() != CV_8UC1 || valid_mask.size() != gray.size())) {
    return absl::InvalidArgumentError(
        "DetectLumen: valid_mask must be empty or CV_8UC1 of the image's size");
  }
  LumenSummary local_summary;
  LumenSummary& sum = summary != nullptr ? *summary : local_summary;
  sum = LumenSummary();

  const int min_side = std::min(gray.cols, gray.rows);
  const double cell_px = options.cell_px > 0.0 ? options.cell_px : std::max(3.0, min_side / 40.0);
  const double sigma_px = options.gaussian_sigma_px > 0.0 ? options.gaussian_sigma_px : cell_px / 3;
  sum.cell_px = cell_px;
  sum.sigma_px = sigma_px;

  WorkingImage work;
  if (!MakeWorkingImage(gray, valid_mask, cell_px, options.min_working_cell_px, &work)) {
    return Lumen();
  }
  cv::Mat smooth;
  cv::GaussianBlur(work.gray, smooth, cv::Size(0, 0), sigma_px / work.factor,
                   sigma_px / work.factor, cv::BORDER_REPLICATE);
  const CellGrid grid = SampleCells(smooth, work.valid, cell_px / work.factor);
  sum.grid_cols = grid.cols;
  sum.grid_rows = grid.rows;
  if (grid.cols < 3 || grid.rows < 3 || grid.valid_cells < 9) return Lumen();

  std::vector<int> region_of;
  const std::vector<Region> regions =
      MergeCells(grid, options.eps_gray, options.max_region_range_gray, &region_of);
  sum.regions = static_cast<int>(regions.size());
  const LumenRegion lumen_region = SelectLumenRegion(grid, regions, region_of, options, &sum);
  if (lumen_region.region < 0) return Lumen();
  const Region& region = regions[lumen_region.region];

  const double dark_threshold_gray = 0.5 * (region.mean_gray + lumen_region.surround_gray);
  std::vector<cv::Point> outline;
  if (options.refine_outline) {
    outline = RefinedOutline(grid, smooth, work.valid, lumen_region, region, dark_threshold_gray);
  }
  if (outline.empty()) outline = LongestOuterContour(grid.ToPixels(lumen_region.cells));
  if (outline.empty()) return Lumen();
  return MeasureLumen(work, smooth, outline, dark_threshold_gray, options);
}

}  // namespace haustra
