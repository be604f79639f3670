#include "core/pipeline/lumen.h"

#include <algorithm>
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
  Lumen lumen;

  const int min_side = std::min(gray.cols, gray.rows);
  const double cell_px = options.cell_px > 0.0 ? options.cell_px : std::max(3.0, min_side / 40.0);
  const double sigma_px = options.gaussian_sigma_px > 0.0 ? options.gaussian_sigma_px : cell_px / 3;
  sum.cell_px = cell_px;
  sum.sigma_px = sigma_px;

  // Working image: area-downsampled by an integer factor.
  int factor = 1;
  if (options.min_working_cell_px > 0.0) {
    factor = std::max(1, static_cast<int>(std::floor(cell_px / options.min_working_cell_px)));
  }
  cv::Mat valid_full;
  bool all_valid = true;
  if (!valid_mask.empty()) {
    cv::compare(valid_mask, 0, valid_full, cv::CMP_NE);
    all_valid = cv::countNonZero(valid_full) == static_cast<int>(valid_full.total());
  }
  cv::Mat work, valid;
  if (factor > 1) {
    const cv::Size size(gray.cols / factor, gray.rows / factor);
    cv::resize(gray, work, size, 0, 0, cv::INTER_AREA);
    if (!all_valid) cv::resize(valid_full, valid, size, 0, 0, cv::INTER_NEAREST);
  } else {
    work = gray;
    valid = valid_full;
  }
  if (work.cols < 4 || work.rows < 4) return lumen;
  if (all_valid) {
    valid = cv::Mat(work.size(), CV_8UC1, cv::Scalar(255));
  } else {
    // Invalid pixels (the fisheye's black corners) take the mean valid gray, so that they do
    // not bleed a dark rim into the smoothed image.
    if (cv::countNonZero(valid) == 0) return lumen;
    const cv::Scalar fill = cv::mean(work, valid);
    cv::Mat filled = work.clone();
    filled.setTo(fill, valid == 0);
    work = filled;
  }
  const double sx = static_cast<double>(gray.cols) / work.cols;
  const double sy = static_cast<double>(gray.rows) / work.rows;
  auto to_full = [&](double xw, double yw) {
    return Eigen::Vector2d((xw + 0.5) * sx - 0.5, (yw + 0.5) * sy - 0.5);
  };

  cv::Mat smooth;
  cv::GaussianBlur(work, smooth, cv::Size(0, 0), sigma_px / factor, sigma_px / factor,
                   cv::BORDER_REPLICATE);
  // Grid of cells (centred in the image), gray of each cell's centre.
  const double cell_w = cell_px / factor;
  const int gcols = static_cast<int>(std::floor(work.cols / cell_w));
  const int grows = static_cast<int>(std::floor(work.rows / cell_w));
  sum.grid_cols = gcols;
  sum.grid_rows = grows;
  if (gcols < 3 || grows < 3) return lumen;
  const double x0 = 0.5 * (work.cols - gcols * cell_w);
  const double y0 = 0.5 * (work.rows - grows * cell_w);
  auto cell_centre = [&](int c, int r) {
    return cv::Point(std::clamp(static_cast<int>(x0 + (c + 0.5) * cell_w), 0, work.cols - 1),
                     std::clamp(static_cast<int>(y0 + (r + 0.5) * cell_w), 0, work.rows - 1));
  };
  const int ncells = gcols * grows;
  std::vector<float> cell_gray(ncells, 0.0f);
  std::vector<uint8_t> cell_valid(ncells, 0);
  int valid_cells = 0;
  for (int r = 0; r < grows; ++r) {
    for (int c = 0; c < gcols; ++c) {
      const cv::Point p = cell_centre(c, r);
      const int i = r * gcols + c;
      // Valid when its centre and its four corners are.
      const cv::Point tl(static_cast<int>(x0 + c * cell_w), static_cast<int>(y0 + r * cell_w));
      const cv::Point br(std::min(work.cols - 1, static_cast<int>(x0 + (c + 1) * cell_w) - 1),
                         std::min(work.rows - 1, static_cast<int>(y0 + (r + 1) * cell_w) - 1));
      cell_valid[i] = valid.at<uint8_t>(p) && valid.at<uint8_t>(tl) && valid.at<uint8_t>(br) &&
                      valid.at<uint8_t>(tl.y, br.x) && valid.at<uint8_t>(br.y, tl.x);
      cell_gray[i] = smooth.at<uint8_t>(p);
      valid_cells += cell_valid[i];
    }
  }
  if (valid_cells < 9) return lumen;

  // Eq. 1: merge neighbours with |g1 - g2| <= eps, most similar pairs first.
  struct Pair {
    float diff;
    int a, b;
  };
  std::vector<Pair> pairs;
  pairs.reserve(2 * ncells);
  for (int r = 0; r < grows; ++r) {
    for (int c = 0; c < gcols; ++c) {
      const int i = r * gcols + c;
      if (!cell_valid[i]) continue;
      if (c + 1 < gcols && cell_valid[i + 1]) {
        const float d = std::abs(cell_gray[i] - cell_gray[i + 1]);
        if (d <= options.eps_gray) pairs.push_back({d, i, i + 1});
      }
      if (r + 1 < grows && cell_valid[i + gcols]) {
        const float d = std::abs(cell_gray[i] - cell_gray[i + gcols]);
        if (d <= options.eps_gray) pairs.push_back({d, i, i + gcols});
      }
    }
  }
  std::stable_sort(pairs.begin(), pairs.end(),
                   [](const Pair& x, const Pair& y) { return x.diff < y.diff; });
  GrayUnionFind uf(cell_gray);
  for (const Pair& p : pairs) uf.Unite(p.a, p.b, options.max_region_range_gray);

  std::vector<int> region_of(ncells, -1);
  std::vector<Region> regions;
  std::vector<int> root_to_region(ncells, -1);
  for (int i = 0; i < ncells; ++i) {
    if (!cell_valid[i]) continue;
    const int root = uf.Find(i);
    if (root_to_region[root] < 0) {
      root_to_region[root] = static_cast<int>(regions.size());
      regions.push_back(Region{root});
    }
    const int k = root_to_region[root];
    region_of[i] = k;
    Region& reg = regions[k];
    ++reg.cells;
    reg.gray_sum += cell_gray[i];
    if (reg.min_cell < 0 || cell_gray[i] < cell_gray[reg.min_cell]) reg.min_cell = i;
  }
  sum.regions = static_cast<int>(regions.size());

  // Candidates: area, darkness, hole test, structure factor (Eq. 2).
  int best = -1;
  double best_surround = 0.0;
  cv::Mat best_cells;
  for (int k = 0; k < static_cast<int>(regions.size()); ++k) {
    Region& reg = regions[k];
    reg.mean_gray = reg.gray_sum / reg.cells;
    const double frac = static_cast<double>(reg.cells) / valid_cells;
    if (frac < options.min_area_fraction || frac > options.max_area_fraction || reg.cells < 4) {
      continue;
    }
    ++sum.candidates;
    if (reg.mean_gray > options.max_lumen_gray) continue;
    if (best >= 0 && reg.mean_gray >= regions[best].mean_gray) continue;  // cannot win

    // Hole test over the region's outline (4-neighbour cell edges).
    cv::Mat cells(grows, gcols, CV_8UC1, cv::Scalar(0));
    int open = 0, closed = 0;
    double surround_sum = 0.0;
    for (int i = 0; i < ncells; ++i) {
      if (region_of[i] != k) continue;
      const int r = i / gcols, c = i % gcols;
      cells.at<uint8_t>(r, c) = 255;
      const int dr[4] = {-1, 1, 0, 0}, dc[4] = {0, 0, -1, 1};
      for (int n = 0; n < 4; ++n) {
        const int rr = r + dr[n], cc = c + dc[n];
        if (rr < 0 || rr >= grows || cc < 0 || cc >= gcols || !cell_valid[rr * gcols + cc]) {
          ++open;
        } else if (region_of[rr * gcols + cc] != k) {
          ++closed;
          surround_sum += cell_gray[rr * gcols + cc];
        }
      }
    }
    if (open + closed == 0 || closed == 0) continue;
    if (static_cast<double>(open) / (open + closed) > options.max_open_outline_fraction) continue;
    const double surround = surround_sum / closed;
    if (surround - reg.mean_gray < options.min_contrast_gray) continue;

    // Eq. 2, normalised: var(||p - p_i||) / mean(||p - p_i||)^2 over the outer contour.
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(cells, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
    if (contours.empty()) continue;
    const auto& contour =
        *std::max_element(contours.begin(), contours.end(),
                          [](const auto& a, const auto& b) { return a.size() < b.size(); });
    cv::Moments m = cv::moments(contour);
    cv::Point2d centre;
    if (m.m00 > 0.0) {
      centre = cv::Point2d(m.m10 / m.m00, m.m01 / m.m00);
    } else {
      for (const cv::Point& q : contour) centre += cv::Point2d(q);
      centre *= 1.0 / contour.size();
    }
    double dsum = 0.0, dsq = 0.0;
    for (const cv::Point& q : contour) {
      const double d = std::hypot(q.x - centre.x, q.y - centre.y);
      dsum += d;
      dsq += d * d;
    }
    const double n = static_cast<double>(contour.size());
    const double dmean = dsum / n;
    const double dvar = std::max(0.0, dsq / n - dmean * dmean);
    // A region of a few cells has a contour distance spread of about a cell from quantisation;
    // the +0.5 cell in the denominator keeps such small disks from failing.
    const double f_norm = dvar / ((dmean + 0.5) * (dmean + 0.5));
    if (f_norm > options.f_th) continue;

    ++sum.accepted;
    best = k;
    best_surround = surround;
    best_cells = cells;
  }
  if (best < 0) return lumen;
  const Region& reg = regions[best];

  // Region in working pixels (cells drawn as rectangles).
  auto cells_to_pixels = [&](const cv::Mat& cells) {
    cv::Mat px(work.size(), CV_8UC1, cv::Scalar(0));
    for (int r = 0; r < grows; ++r) {
      for (int c = 0; c < gcols; ++c) {
        if (!cells.at<uint8_t>(r, c)) continue;
        const cv::Point tl(static_cast<int>(std::floor(x0 + c * cell_w)),
                           static_cast<int>(std::floor(y0 + r * cell_w)));
        const cv::Point br(static_cast<int>(std::floor(x0 + (c + 1) * cell_w)) - 1,
                           static_cast<int>(std::floor(y0 + (r + 1) * cell_w)) - 1);
        cv::rectangle(px, tl, br, cv::Scalar(255), cv::FILLED);
      }
    }
    return px;
  };

  const double t = 0.5 * (reg.mean_gray + best_surround);  // dark / bright midpoint
  std::vector<cv::Point> outline;
  if (options.refine_outline) {
    cv::Mat grown;
    cv::dilate(best_cells, grown, cv::Mat(), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
    for (int i = 0; i < ncells; ++i) {
      if (!cell_valid[i]) grown.at<uint8_t>(i / gcols, i % gcols) = 0;
    }
    cv::Mat allowed = cells_to_pixels(grown);
    cv::bitwise_and(allowed, valid, allowed);
    cv::Mat dark;
    cv::compare(smooth, t, dark, cv::CMP_LT);
    cv::bitwise_and(dark, allowed, dark);
    const int mr = reg.min_cell / gcols, mc = reg.min_cell % gcols;
    const cv::Point seed = cell_centre(mc, mr);
    if (dark.at<uint8_t>(seed)) {
      cv::Mat labels;
      cv::connectedComponents(dark, labels, 8, CV_32S);
      const int seed_label = labels.at<int>(seed);
      cv::Mat comp = labels == seed_label;
      std::vector<std::vector<cv::Point>> contours;
      cv::findContours(comp, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
      for (auto& c : contours) {
        if (cv::pointPolygonTest(c, seed, false) >= 0) {
          outline = std::move(c);
          break;
        }
      }
    }
  }
  if (outline.empty()) {
    cv::Mat px = cells_to_pixels(best_cells);
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(px, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
    if (contours.empty()) return lumen;
    outline = *std::max_element(contours.begin(), contours.end(),
                                [](const auto& a, const auto& b) { return a.size() < b.size(); });
  }

  // Filled outline: centre, area, mean gray.
  cv::Mat filled(work.size(), CV_8UC1, cv::Scalar(0));
  cv::drawContours(filled, std::vector<std::vector<cv::Point>>{outline}, 0, cv::Scalar(255),
                   cv::FILLED);
  const cv::Moments m = cv::moments(filled, true);
  if (m.m00 <= 0.0) return lumen;
  lumen.found = true;
  lumen.centre_px = to_full(m.m10 / m.m00, m.m01 / m.m00);
  if (options.darkness_weighted_centre) {
    // Weights t - gray inside the outline: the darkest (farthest) part pulls the centre.
    cv::Mat w;
    cv::subtract(cv::Scalar(t), smooth, w, filled, CV_32F);
    cv::max(w, 0.0, w);
    w.setTo(0, filled == 0);
    const cv::Moments mw = cv::moments(w, false);
    if (mw.m00 > 0.0) lumen.centre_px = to_full(mw.m10 / mw.m00, mw.m01 / mw.m00);
  }
  lumen.area_px = m.m00 * sx * sy;
  lumen.mean_gray = cv::mean(smooth, filled)[0];
  lumen.outline_px.reserve(outline.size());
  for (const cv::Point& q : outline) lumen.outline_px.push_back(to_full(q.x, q.y));
  return lumen;
}

}  // namespace haustra
