#include "core/pipeline/lumen.h"

#include <algorithm>
#include <cmath>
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

// Threshold levels at quantiles of the valid smoothed gray, increasing, without repeats; and
// that gray's median.
struct Levels {
  std::vector<float> grays;
  double median_gray = 0.0;
};

Levels LevelGrays(const WorkingImage& work, const LumenOptions& options) {
  std::vector<float> grays;
  grays.reserve(work.valid_pixels);
  for (int y = 0; y < work.smooth.rows; ++y) {
    const float* s = work.smooth.ptr<float>(y);
    const uint8_t* v = work.valid.ptr<uint8_t>(y);
    for (int x = 0; x < work.smooth.cols; ++x) {
      if (v[x]) grays.push_back(s[x]);
    }
  }
  std::sort(grays.begin(), grays.end());
  Levels out;
  out.median_gray = grays[grays.size() / 2];
  std::vector<float>& levels = out.grays;
  for (int k = 0; k < options.levels; ++k) {
    const double q = options.min_level_quantile +
                     (options.max_level_quantile - options.min_level_quantile) * k /
                         (options.levels - 1);
    const size_t i = std::min(grays.size() - 1, static_cast<size_t>(q * (grays.size() - 1)));
    if (levels.empty() || grays[i] > levels.back()) levels.push_back(grays[i]);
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

// Scores one component (its box-sized mask) at one level; false when it cannot be the lumen.
bool ScoreCandidate(const WorkingImage& work, const cv::Mat& component, const cv::Rect& box,
                    int area, float level_gray, const LumenOptions& options,
                    const Eigen::Vector2d* prior_working, double prior_sigma_px,
                    Candidate* out) {
  const double radius = std::sqrt(area / M_PI);
  const int band = std::max(2, static_cast<int>(std::lround(options.band_fraction * radius)));
  const cv::Rect image_rect(0, 0, work.smooth.cols, work.smooth.rows);
  const cv::Rect outer =
      cv::Rect(box.x - band, box.y - band, box.width + 2 * band, box.height + 2 * band) &
      image_rect;
  cv::Mat in_outer(outer.size(), CV_8UC1, cv::Scalar(0));
  component.copyTo(in_outer(box - outer.tl()));
  cv::Mat grown;
  cv::dilate(in_outer, grown,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * band + 1, 2 * band + 1)));
  const cv::Mat valid_outer = work.valid(outer);
  const cv::Mat surround = grown & ~in_outer & valid_outer;
  if (cv::countNonZero(surround) == 0) return false;
  const cv::Mat smooth_outer = work.smooth(outer);
  const double inside = cv::mean(smooth_outer, in_outer)[0];
  const double around = cv::mean(smooth_outer, surround)[0];
  if (!(around > 0.0)) return false;
  const double contrast = std::max(0.0, (around - inside) / around);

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
  double prior = 1.0;
  if (prior_working != nullptr) {
    const Eigen::Vector2d centre(box.x + m.m10 / m.m00, box.y + m.m01 / m.m00);
    const double d2 = (centre - *prior_working).squaredNorm();
    prior += options.prior_weight * std::exp(-d2 / (2.0 * prior_sigma_px * prior_sigma_px));
  }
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
  cv::Mat below, labels, stats, centroids;
  const Levels levels = LevelGrays(work, options);
  sum.median_gray = levels.median_gray;
  for (const float level : levels.grays) {
    ++sum.levels;
    cv::compare(work.smooth, level, below, cv::CMP_LE);
    below &= work.valid;
    const int n = cv::connectedComponentsWithStats(below, labels, stats, centroids, 8, CV_32S);
    for (int k = 1; k < n; ++k) {
      const int area = stats.at<int>(k, cv::CC_STAT_AREA);
      if (area < min_area || area > max_area) continue;
      ++sum.candidates;
      const cv::Rect box(stats.at<int>(k, cv::CC_STAT_LEFT), stats.at<int>(k, cv::CC_STAT_TOP),
                         stats.at<int>(k, cv::CC_STAT_WIDTH), stats.at<int>(k, cv::CC_STAT_HEIGHT));
      const cv::Mat component = labels(box) == k;
      Candidate candidate;
      if (!ScoreCandidate(work, component, box, area, level, options,
                          has_prior ? &prior_working : nullptr, prior_sigma_px, &candidate)) {
        continue;
      }
      sum.best_score = std::max(sum.best_score, candidate.score);
      if (candidate.score < options.min_score) continue;
      if (!have_best || candidate.choice_score > best.choice_score) {
        best = std::move(candidate);
        have_best = true;
      }
    }
  }
  if (!have_best) return Lumen();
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
