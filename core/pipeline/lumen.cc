#include "core/pipeline/lumen.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "absl/strings/str_cat.h"

namespace haustra {

absl::Status LumenOptions::Validate() const {
  auto in = [](double v, double lo, double hi) { return v >= lo && v <= hi; };
  if (!in(working_side_px, 32.0, 1024.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("working_side_px must be in [32, 1024], got ", working_side_px));
  }
  if (!in(specular_size_fraction, 0.0, 0.2)) {
    return absl::InvalidArgumentError(
        absl::StrCat("specular_size_fraction must be in [0, 0.2], got ", specular_size_fraction));
  }
  if (!(smoothing_fraction > 0.0 && smoothing_fraction <= 0.1)) {
    return absl::InvalidArgumentError(
        absl::StrCat("smoothing_fraction must be in (0, 0.1], got ", smoothing_fraction));
  }
  if (levels < 2 || levels > 256) {
    return absl::InvalidArgumentError(absl::StrCat("levels must be in [2, 256], got ", levels));
  }
  if (!(in(min_level_quantile, 0.0, 1.0) && in(max_level_quantile, 0.0, 1.0) &&
        min_level_quantile < max_level_quantile)) {
    return absl::InvalidArgumentError(
        absl::StrCat("need 0 <= min_level_quantile < max_level_quantile <= 1, got ",
                     min_level_quantile, ", ", max_level_quantile));
  }
  if (!(in(min_area_fraction, 0.0, 1.0) && in(max_area_fraction, 0.0, 1.0) &&
        min_area_fraction < max_area_fraction)) {
    return absl::InvalidArgumentError(
        absl::StrCat("need 0 <= min_area_fraction < max_area_fraction <= 1, got ",
                     min_area_fraction, ", ", max_area_fraction));
  }
  if (!(band_fraction > 0.0 && band_fraction <= 4.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("band_fraction must be in (0, 4], got ", band_fraction));
  }
  if (!in(min_solidity, 0.0, 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("min_solidity must be in [0, 1], got ", min_solidity));
  }
  if (!in(min_aspect, 0.0, 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("min_aspect must be in [0, 1], got ", min_aspect));
  }
  if (!in(min_score, 0.0, 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("min_score must be in [0, 1], got ", min_score));
  }
  if (!(core_fraction > 0.0 && core_fraction <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("core_fraction must be in (0, 1], got ", core_fraction));
  }
  if (!(prior_weight >= 0.0 && std::isfinite(prior_weight))) {
    return absl::InvalidArgumentError(
        absl::StrCat("prior_weight must be >= 0, got ", prior_weight));
  }
  if (!(prior_sigma_fraction > 0.0 && std::isfinite(prior_sigma_fraction))) {
    return absl::InvalidArgumentError(
        absl::StrCat("prior_sigma_fraction must be > 0, got ", prior_sigma_fraction));
  }
  return absl::OkStatus();
}

namespace {

// The image the levels run on: the input area-downsampled by an integer factor, speculars
// removed, smoothed within the valid mask.
struct WorkingImage {
  cv::Mat smooth;  // CV_32FC1, 0..255; invalid pixels hold 0 (never read)
  cv::Mat valid;   // CV_8UC1, 255 = every input pixel under it is valid
  int valid_pixels = 0;
  double input_px_per_working_x = 1.0;
  double input_px_per_working_y = 1.0;

  // A working-image position (pixel centres at integers) in input pixels.
  Eigen::Vector2d ToInput(double x_working, double y_working) const {
    return Eigen::Vector2d((x_working + 0.5) * input_px_per_working_x - 0.5,
                           (y_working + 0.5) * input_px_per_working_y - 0.5);
  }
};

// False when no lumen can be sought: the working image is under 8 x 8 px or has too few valid
// pixels.
bool MakeWorkingImage(const cv::Mat& gray, const cv::Mat& valid_mask, const LumenOptions& options,
                      WorkingImage* out) {
  WorkingImage& work = *out;
  const int min_side = std::min(gray.cols, gray.rows);
  const int factor =
      std::max(1, static_cast<int>(std::floor(min_side / options.working_side_px)));
  const cv::Size size(gray.cols / factor, gray.rows / factor);
  if (size.width < 8 || size.height < 8) return false;

  cv::Mat valid_full;
  if (valid_mask.empty()) {
    valid_full = cv::Mat(gray.size(), CV_8UC1, cv::Scalar(255));
  } else {
    cv::compare(valid_mask, 0, valid_full, cv::CMP_NE);
  }
  cv::Mat gray_small, valid_small;
  if (factor > 1) {
    cv::resize(gray, gray_small, size, 0, 0, cv::INTER_AREA);
    cv::resize(valid_full, valid_small, size, 0, 0, cv::INTER_AREA);
  } else {
    gray_small = gray;
    valid_small = valid_full;
  }
  cv::compare(valid_small, 254, work.valid, cv::CMP_GT);  // every pixel under it valid
  work.valid_pixels = cv::countNonZero(work.valid);
  if (work.valid_pixels < 64) return false;

  // Invalid pixels take the mean valid gray so the opening and the Gaussian see no black rim;
  // the normalised convolution below then ignores them.
  cv::Mat filled = gray_small.clone();
  filled.setTo(cv::mean(gray_small, work.valid), work.valid == 0);
  const int work_side = std::min(size.width, size.height);
  const int specular_px = static_cast<int>(std::lround(options.specular_size_fraction * work_side));
  if (specular_px >= 2) {
    const cv::Mat kernel = cv::getStructuringElement(
        cv::MORPH_ELLIPSE, cv::Size(2 * (specular_px / 2) + 1, 2 * (specular_px / 2) + 1));
    cv::morphologyEx(filled, filled, cv::MORPH_OPEN, kernel);
  }
  cv::Mat value, weight;
  filled.convertTo(value, CV_32F);
  work.valid.convertTo(weight, CV_32F, 1.0 / 255.0);
  value = value.mul(weight);
  const double sigma = std::max(0.5, options.smoothing_fraction * work_side);
  cv::GaussianBlur(value, value, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
  cv::GaussianBlur(weight, weight, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
  cv::divide(value, cv::max(weight, 1e-3), work.smooth);
  work.smooth.setTo(0.0f, work.valid == 0);
  work.input_px_per_working_x = static_cast<double>(gray.cols) / size.width;
  work.input_px_per_working_y = static_cast<double>(gray.rows) / size.height;
  return true;
}

// The levels fall on the edges of 1/8 gray level bins.
constexpr int kLevelBinsPerGray = 8;
constexpr int kLevelBins = 256 * kLevelBinsPerGray;

// The valid pixels of the smoothed working image by increasing gray (a counting sort into the
// level bins; within a bin, in image order), and how many lie in each bin or below.
struct PixelsByGray {
  std::vector<int> pixels;             // indices into the working image
  std::vector<int> through_bin;        // [b] = valid pixels in bins 0..b
};

PixelsByGray SortPixelsByGray(const WorkingImage& work) {
  const int n = work.smooth.cols * work.smooth.rows;
  const float* gray = work.smooth.ptr<float>();
  const uint8_t* valid = work.valid.ptr<uint8_t>();
  auto bin_of = [&](int i) {
    return std::clamp(static_cast<int>(gray[i] * kLevelBinsPerGray), 0, kLevelBins - 1);
  };
  PixelsByGray out;
  out.through_bin.assign(kLevelBins, 0);
  for (int i = 0; i < n; ++i)
    if (valid[i]) ++out.through_bin[bin_of(i)];
  std::partial_sum(out.through_bin.begin(), out.through_bin.end(), out.through_bin.begin());
  std::vector<int> next(kLevelBins, 0);  // where bin b's next pixel goes
  for (int b = 1; b < kLevelBins; ++b) next[b] = out.through_bin[b - 1];
  out.pixels.resize(out.through_bin.back());
  for (int i = 0; i < n; ++i)
    if (valid[i]) out.pixels[next[bin_of(i)]++] = i;
  return out;
}

// Threshold levels at quantiles of the valid smoothed gray, increasing, without repeats; and
// that gray's median.
struct Levels {
  std::vector<float> grays;
  double median_gray = 0.0;
};

Levels LevelGrays(const PixelsByGray& sorted, const LumenOptions& options) {
  // The gray below which a fraction q of the valid pixels lie (the upper edge of its bin).
  const std::vector<int>& through = sorted.through_bin;
  const double total = through.back();
  auto quantile = [&](double q) {
    const int bin = static_cast<int>(
        std::lower_bound(through.begin(), through.end(), std::max(1.0, q * total)) - through.begin());
    return static_cast<float>((bin + 1.0) / kLevelBinsPerGray);
  };
  Levels out;
  out.median_gray = quantile(0.5);
  for (int k = 0; k < options.levels; ++k) {
    const double q = options.min_level_quantile +
                     (options.max_level_quantile - options.min_level_quantile) * k /
                         (options.levels - 1);
    const float gray = quantile(q);
    if (out.grays.empty() || gray > out.grays.back()) out.grays.push_back(gray);
  }
  return out;
}

struct Candidate {
  double score = 0.0;         // contrast * closed * shape
  double choice_score = 0.0;  // score * prior
  float level_gray = 0.0f;
  cv::Rect box;  // of the component, working px
  cv::Mat mask;  // box-sized CV_8UC1, 255 = in the component
  double mean_gray = 0.0;
  double surround_gray = 0.0;
  double contrast = 0.0;
  double closed = 0.0;
  double solidity = 0.0;
  double aspect = 0.0;
};

// Union-find over the pixels of a width x height image, added one at a time; a pixel joins its
// added 8-neighbours' components. Each component keeps its area, gray sum and box.
class PixelComponents {
 public:
  struct Stats {
    int area = 0;
    double gray_sum = 0.0;
    int64_t x_sum = 0, y_sum = 0;  // of the pixels' coordinates: the centroid without the mask
    int min_x = 0, min_y = 0, max_x = 0, max_y = 0;
  };
  PixelComponents(int width, int height, const float* gray)
      : width_(width), height_(height), gray_(gray), parent_(width * height, -1),
        stats_(width * height) {}

  // Adds pixel p; true when it starts a component of its own (no added neighbour).
  bool Add(int p) {
    parent_[p] = p;
    Stats& s = stats_[p];
    s.area = 1;
    s.gray_sum = gray_[p];
    s.min_x = s.max_x = p % width_;
    s.min_y = s.max_y = p / width_;
    const int x = p % width_, y = p / width_;
    s.x_sum = x;
    s.y_sum = y;
    bool joined = false;
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int nx = x + dx, ny = y + dy;
        if ((dx == 0 && dy == 0) || nx < 0 || ny < 0 || nx >= width_ || ny >= height_) continue;
        const int q = ny * width_ + nx;
        if (parent_[q] < 0) continue;
        Unite(q, p);  // q's root wins a tie: p is in no list of roots
        joined = true;
      }
    }
    return !joined;
  }
  bool IsRoot(int p) const { return parent_[p] == p; }
  const Stats& StatsOf(int root) const { return stats_[root]; }
  // The box-sized CV_8UC1 mask (255 = in the component) of root's component.
  cv::Mat MaskOf(int root, const cv::Rect& box) {
    cv::Mat mask(box.size(), CV_8UC1, cv::Scalar(0));
    for (int y = 0; y < box.height; ++y) {
      for (int x = 0; x < box.width; ++x) {
        const int p = (box.y + y) * width_ + box.x + x;
        if (parent_[p] >= 0 && Find(p) == root) mask.at<uint8_t>(y, x) = 255;
      }
    }
    return mask;
  }

 private:
  int Find(int p) {
    while (parent_[p] != p) {
      parent_[p] = parent_[parent_[p]];
      p = parent_[p];
    }
    return p;
  }
  void Unite(int a, int b) {
    a = Find(a);
    b = Find(b);
    if (a == b) return;
    if (stats_[a].area < stats_[b].area) std::swap(a, b);
    parent_[b] = a;
    Stats& s = stats_[a];
    const Stats& t = stats_[b];
    s.area += t.area;
    s.gray_sum += t.gray_sum;
    s.x_sum += t.x_sum;
    s.y_sum += t.y_sum;
    s.min_x = std::min(s.min_x, t.min_x);
    s.min_y = std::min(s.min_y, t.min_y);
    s.max_x = std::max(s.max_x, t.max_x);
    s.max_y = std::max(s.max_y, t.max_y);
  }

  int width_, height_;
  const float* gray_;
  std::vector<int> parent_;  // -1 = not added
  std::vector<Stats> stats_;
};

// The prior factor of a candidate whose centroid is centre (working px): 1 + prior_weight
// exp(-d^2 / (2 sigma^2)), d its distance from the previous frame's lumen (prior_working); 1
// without a prior.
double PriorFactor(const Eigen::Vector2d& centre, const Eigen::Vector2d* prior_working,
                   double prior_sigma_px, const LumenOptions& options) {
  if (prior_working == nullptr) return 1.0;
  const double d2 = (centre - *prior_working).squaredNorm();
  return 1.0 + options.prior_weight * std::exp(-d2 / (2.0 * prior_sigma_px * prior_sigma_px));
}

// The surround band's width, working px: band_fraction of a component's equivalent radius.
int BandPx(int area, const LumenOptions& options) {
  return std::max(2, static_cast<int>(std::lround(options.band_fraction * std::sqrt(area / M_PI))));
}

// Scores one component (its box-sized mask) at one level; false when it cannot be the lumen.
// prior: the component's prior factor (PriorFactor of its centroid). Candidates whose contrast
// cannot beat min_score, or best_choice (the best choice score so far) with their prior, are
// rejected before their outline and shape are measured.
bool ScoreCandidate(const WorkingImage& work, const cv::Mat& component, const cv::Rect& box,
                    int area, float level_gray, const LumenOptions& options, double prior,
                    double best_choice, Candidate* out) {
  const int band = BandPx(area, options);
  const cv::Rect image_rect(0, 0, work.smooth.cols, work.smooth.rows);
  const cv::Rect outer =
      cv::Rect(box.x - band, box.y - band, box.width + 2 * band, box.height + 2 * band) &
      image_rect;
  cv::Mat in_outer(outer.size(), CV_8UC1, cv::Scalar(0));
  component.copyTo(in_outer(box - outer.tl()));
  cv::Mat grown;
  cv::dilate(in_outer, grown,
             cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * band + 1, 2 * band + 1)));
  const cv::Mat valid_outer = work.valid(outer);
  const cv::Mat surround = grown & ~in_outer & valid_outer;
  if (cv::countNonZero(surround) == 0) return false;
  const cv::Mat smooth_outer = work.smooth(outer);
  const double inside = cv::mean(smooth_outer, in_outer)[0];
  const double around = cv::mean(smooth_outer, surround)[0];
  if (!(around > 0.0)) return false;
  const double contrast = std::max(0.0, (around - inside) / around);
  if (contrast < options.min_score || contrast * prior <= best_choice) return false;

  // The outline's pixels (in the component, with a 4-neighbour outside it): open when that
  // neighbour is off the image or invalid.
  int open = 0, outline = 0;
  for (int y = 0; y < component.rows; ++y) {
    for (int x = 0; x < component.cols; ++x) {
      if (!component.at<uint8_t>(y, x)) continue;
      const int gx = box.x + x, gy = box.y + y;
      bool on_outline = false, is_open = false;
      const int dx[4] = {1, -1, 0, 0}, dy[4] = {0, 0, 1, -1};
      for (int n = 0; n < 4; ++n) {
        const int nx = gx + dx[n], ny = gy + dy[n];
        if (nx < 0 || ny < 0 || nx >= work.valid.cols || ny >= work.valid.rows ||
            !work.valid.at<uint8_t>(ny, nx)) {
          on_outline = is_open = true;
        } else if (nx < box.x || ny < box.y || nx >= box.x + box.width ||
                   ny >= box.y + box.height || !component.at<uint8_t>(ny - box.y, nx - box.x)) {
          on_outline = true;
        }
      }
      outline += on_outline;
      open += is_open;
    }
  }
  if (outline == 0) return false;
  const double closed = 1.0 - static_cast<double>(open) / outline;

  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(component, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  if (contours.empty()) return false;
  std::vector<cv::Point> points;
  for (const auto& c : contours) points.insert(points.end(), c.begin(), c.end());
  std::vector<cv::Point> hull;
  cv::convexHull(points, hull);
  const double hull_area = std::max(1.0, cv::contourArea(hull));
  const double solidity = std::min(1.0, area / hull_area);
  // Elongation: the ratio of the minor to the major axis of the component's second moments.
  const cv::Moments m = cv::moments(component, true);
  const double mu20 = m.mu20 / m.m00, mu02 = m.mu02 / m.m00, mu11 = m.mu11 / m.m00;
  const double spread = std::sqrt(4.0 * mu11 * mu11 + (mu20 - mu02) * (mu20 - mu02));
  const double major = 0.5 * (mu20 + mu02 + spread), minor = 0.5 * (mu20 + mu02 - spread);
  const double aspect = major > 0.0 ? std::sqrt(std::max(0.0, minor) / major) : 1.0;
  const double shape =
      (options.min_solidity > 0.0 ? std::min(1.0, solidity / options.min_solidity) : 1.0) *
      (options.min_aspect > 0.0 ? std::pow(std::min(1.0, aspect / options.min_aspect), 2) : 1.0);

  out->score = contrast * closed * shape;
  out->choice_score = out->score * prior;
  out->level_gray = level_gray;
  out->box = box;
  out->mask = component.clone();
  out->mean_gray = inside;
  out->surround_gray = around;
  out->contrast = contrast;
  out->closed = closed;
  out->solidity = solidity;
  out->aspect = aspect;
  return true;
}

// Centre, area, mean gray, outline and confidence, in input px. The centre is the centroid of
// the candidate's darkest part (gray below min + core_fraction (level - min)), weighted by how
// far below that it is: the bottom of the basin, the far end of the tube.
Lumen MeasureLumen(const WorkingImage& work, const Candidate& best, double core_fraction) {
  Lumen lumen;
  const cv::Mat smooth = work.smooth(best.box);
  double min_gray = 0.0;
  cv::minMaxLoc(smooth, &min_gray, nullptr, nullptr, nullptr, best.mask);
  const double core_gray = min_gray + core_fraction * (best.level_gray - min_gray);
  cv::Mat weight;
  cv::subtract(cv::Scalar(core_gray), smooth, weight, cv::noArray(), CV_32F);
  cv::max(weight, 0.0, weight);
  weight.setTo(0.0f, best.mask == 0);
  cv::Moments m = cv::moments(weight, false);
  if (!(m.m00 > 0.0)) m = cv::moments(best.mask, true);
  if (!(m.m00 > 0.0)) return lumen;
  lumen.found = true;
  lumen.centre_px = work.ToInput(best.box.x + m.m10 / m.m00, best.box.y + m.m01 / m.m00);
  lumen.area_px = cv::countNonZero(best.mask) * work.input_px_per_working_x *
                  work.input_px_per_working_y;
  lumen.mean_gray = best.mean_gray;
  lumen.confidence = best.score;
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(best.mask, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE,
                   best.box.tl());
  if (!contours.empty()) {
    const auto& longest = *std::max_element(
        contours.begin(), contours.end(),
        [](const auto& a, const auto& b) { return a.size() < b.size(); });
    lumen.outline_px.reserve(longest.size());
    for (const cv::Point& p : longest) lumen.outline_px.push_back(work.ToInput(p.x, p.y));
  }
  return lumen;
}

}  // namespace

absl::StatusOr<Lumen> DetectLumen(const cv::Mat& gray, const cv::Mat& valid_mask,
                                  const LumenOptions& options, const Lumen* prior,
                                  LumenSummary* summary) {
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

  WorkingImage work;
  if (!MakeWorkingImage(gray, valid_mask, options, &work)) return Lumen();
  sum.working_cols = work.smooth.cols;
  sum.working_rows = work.smooth.rows;
  const double work_side = std::min(work.smooth.cols, work.smooth.rows);
  Eigen::Vector2d prior_working;
  const bool has_prior = prior != nullptr && prior->found && prior->centre_px.allFinite() &&
                         options.prior_weight > 0.0;
  if (has_prior) {
    prior_working = Eigen::Vector2d((prior->centre_px.x() + 0.5) / work.input_px_per_working_x - 0.5,
                                    (prior->centre_px.y() + 0.5) / work.input_px_per_working_y - 0.5);
  }
  const double prior_sigma_px = options.prior_sigma_fraction * work_side;
  const int min_area = std::max(4, static_cast<int>(options.min_area_fraction * work.valid_pixels));
  const int max_area = static_cast<int>(options.max_area_fraction * work.valid_pixels);

  Candidate best;
  bool have_best = false;
  const PixelsByGray sorted = SortPixelsByGray(work);
  const Levels levels = LevelGrays(sorted, options);
  sum.median_gray = levels.median_gray;
  // A cheap estimate of each candidate's contrast first (integral images: its surround taken as
  // the valid pixels of its box grown by the band, less its own), so that the exact score is
  // computed only for candidates that could win: within kEstimateSlack of it.
  constexpr double kEstimateSlack = 1.25;
  cv::Mat valid_01, weighted, integral_gray, integral_valid;
  work.valid.convertTo(valid_01, CV_32F, 1.0 / 255.0);
  cv::multiply(work.smooth, valid_01, weighted);
  cv::integral(weighted, integral_gray, CV_64F);
  cv::integral(valid_01, integral_valid, CV_64F);
  auto box_sum = [](const cv::Mat& integral, const cv::Rect& r) {
    return integral.at<double>(r.y + r.height, r.x + r.width) - integral.at<double>(r.y, r.x + r.width) -
           integral.at<double>(r.y + r.height, r.x) + integral.at<double>(r.y, r.x);
  };
  const cv::Rect image_rect(0, 0, work.smooth.cols, work.smooth.rows);
  // The components of every level at once: the valid pixels are added in increasing gray to a
  // union-find (8-neighbours) that keeps each component's area, gray sum and box; after the
  // pixels of a level, its components are the roots.
  const int width = work.smooth.cols, height = work.smooth.rows;
  const float* smooth_gray = work.smooth.ptr<float>();
  const std::vector<int>& order = sorted.pixels;
  PixelComponents components(width, height, smooth_gray);
  std::vector<int> roots;
  size_t next = 0;
  for (const float level : levels.grays) {
    ++sum.levels;
    for (; next < order.size() && smooth_gray[order[next]] <= level; ++next) {
      if (components.Add(order[next])) roots.push_back(order[next]);
    }
    std::erase_if(roots, [&](int r) { return !components.IsRoot(r); });
    for (const int root : roots) {
      const PixelComponents::Stats& c = components.StatsOf(root);
      const int area = c.area;
      if (area < min_area || area > max_area) continue;
      ++sum.candidates;
      const cv::Rect box(c.min_x, c.min_y, c.max_x - c.min_x + 1, c.max_y - c.min_y + 1);
      const int band = BandPx(area, options);
      const cv::Rect outer =
          cv::Rect(box.x - band, box.y - band, box.width + 2 * band, box.height + 2 * band) &
          image_rect;
      const double around_pixels = box_sum(integral_valid, outer) - area;
      if (around_pixels <= 0.0) continue;
      const double inside = c.gray_sum / area;
      const double around = (box_sum(integral_gray, outer) - c.gray_sum) / around_pixels;
      const double estimate = around > 0.0 ? (around - inside) / around : 0.0;
      // The candidate's own prior (its centroid from the component's sums), not the largest.
      const double prior_factor =
          PriorFactor(Eigen::Vector2d(static_cast<double>(c.x_sum) / area, static_cast<double>(c.y_sum) / area),
                      has_prior ? &prior_working : nullptr, prior_sigma_px, options);
      if (estimate * kEstimateSlack < options.min_score ||
          (have_best && estimate * kEstimateSlack * prior_factor <= best.choice_score)) {
        continue;
      }
      ++sum.scored;
      const cv::Mat component = components.MaskOf(root, box);
      Candidate candidate;
      if (!ScoreCandidate(work, component, box, area, level, options, prior_factor,
                          have_best ? best.choice_score : 0.0, &candidate)) {
        continue;
      }
      if (candidate.score < options.min_score) continue;
      if (!have_best || candidate.choice_score > best.choice_score) {
        best = std::move(candidate);
        have_best = true;
      }
    }
  }
  if (!have_best) return Lumen();
  sum.best_score = best.score;
  sum.level_gray = best.level_gray;
  sum.inside_gray = best.mean_gray;
  sum.surround_gray = best.surround_gray;
  sum.contrast = best.contrast;
  sum.closed = best.closed;
  sum.solidity = best.solidity;
  sum.aspect = best.aspect;
  return MeasureLumen(work, best, options.core_fraction);
}

}  // namespace haustra
