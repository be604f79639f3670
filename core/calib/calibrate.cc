#include "core/calib/calibrate.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <regex>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace haustra::calib {
namespace {

namespace fs = std::filesystem;

constexpr double kRadToDeg = 180.0 / 3.14159265358979323846;

// Shortest distance between horizontal or vertical neighbours of a cols x rows grid.
double CornerSpacing(const std::vector<cv::Point2f>& c, int cols, int rows) {
  double best = std::numeric_limits<double>::infinity();
  for (int r = 0; r < rows; ++r) {
    for (int k = 0; k < cols; ++k) {
      const cv::Point2f& p = c[r * cols + k];
      if (k + 1 < cols)
        best = std::min(best, static_cast<double>(cv::norm(c[r * cols + k + 1] - p)));
      if (r + 1 < rows)
        best = std::min(best, static_cast<double>(cv::norm(c[(r + 1) * cols + k] - p)));
    }
  }
  return best;
}

// Pixel centres are at integer coordinates: a resize by s maps x to (x + 0.5) s - 0.5.
cv::Point2f ToScale(const cv::Point2f& p, double from_scale, double to_scale) {
  const double s = to_scale / from_scale;
  return {static_cast<float>((p.x + 0.5) * s - 0.5), static_cast<float>((p.y + 0.5) * s - 0.5)};
}

cv::Mat ToGray8(const cv::Mat& image) {
  cv::Mat gray;
  if (image.channels() == 1) {
    gray = image;
  } else if (image.channels() == 3) {
    cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  } else {
    cv::cvtColor(image, gray, cv::COLOR_BGRA2GRAY);
  }
  return gray;
}

void RefineSubPix(const cv::Mat& gray, int max_half_window_px, int cols, int rows,
                  std::vector<cv::Point2f>& corners) {
  const double spacing = CornerSpacing(corners, cols, rows);
  const int half = std::min(max_half_window_px, static_cast<int>(std::floor(0.4 * spacing)));
  if (half < 1) return;
  cv::cornerSubPix(gray, corners, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS | cv::TermCriteria::COUNT, 40, 1e-3));
}

struct SolverOutput {
  cv::Matx33d K;
  std::vector<double> D;
  std::vector<cv::Vec3d> rvecs, tvecs;
  double rms_px = 0.0;
  bool staged = false;
};

// One solver run over the given views; throws cv::Exception as OpenCV does.
// staged (kannala_brandt): first with k3 = k4 = 0, then the full model from that estimate
// (CALIB_USE_INTRINSIC_GUESS). cv::fisheye's default start (f = max(w, h) / pi, D = 0) can
// step into distortions whose inverse fails on wide-angle corners ("fabs(norm_u1) > 0"), a
// failure of the path rather than of any view.
SolverOutput RunSolver(const CalibrationOptions& o, cv::Size size,
                       const std::vector<std::vector<cv::Point3f>>& object_points,
                       const std::vector<std::vector<cv::Point2f>>& image_points, bool staged) {
  SolverOutput out;
  const cv::TermCriteria criteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, o.max_iterations,
                                  o.epsilon);
  if (o.model == CameraModel::kKannalaBrandt) {
    int flags = 0;
    if (o.fix_skew) flags |= cv::fisheye::CALIB_FIX_SKEW;
    if (o.recompute_extrinsic) flags |= cv::fisheye::CALIB_RECOMPUTE_EXTRINSIC;
    if (o.check_conditioning) flags |= cv::fisheye::CALIB_CHECK_COND;
    if (o.fix_principal_point) flags |= cv::fisheye::CALIB_FIX_PRINCIPAL_POINT;
    std::vector<std::vector<cv::Point3d>> obj(object_points.size());
    std::vector<std::vector<cv::Point2d>> img(image_points.size());
    for (size_t v = 0; v < obj.size(); ++v) {
      obj[v].assign(object_points[v].begin(), object_points[v].end());
      img[v].assign(image_points[v].begin(), image_points[v].end());
    }
    cv::Mat K, D;
    std::vector<cv::Mat> rvecs, tvecs;
    if (staged) {
      cv::fisheye::calibrate(obj, img, size, K, D, rvecs, tvecs,
                             flags | cv::fisheye::CALIB_FIX_K3 | cv::fisheye::CALIB_FIX_K4,
                             criteria);
      flags |= cv::fisheye::CALIB_USE_INTRINSIC_GUESS;
      rvecs.clear();
      tvecs.clear();
    }
    out.rms_px = cv::fisheye::calibrate(obj, img, size, K, D, rvecs, tvecs, flags, criteria);
    out.K = cv::Matx33d(K);
    D = D.reshape(1, 1);
    D.convertTo(D, CV_64F);
    out.D.assign(D.ptr<double>(), D.ptr<double>() + D.total());
    for (size_t v = 0; v < rvecs.size(); ++v) {
      out.rvecs.emplace_back(rvecs[v].reshape(1, 3));
      out.tvecs.emplace_back(tvecs[v].reshape(1, 3));
    }
  } else {
    int flags = 0;
    if (o.fix_principal_point) flags |= cv::CALIB_FIX_PRINCIPAL_POINT;
    if (!o.pinhole_k3) flags |= cv::CALIB_FIX_K3;
    cv::Mat K, D;
    std::vector<cv::Mat> rvecs, tvecs;
    out.rms_px =
        cv::calibrateCamera(object_points, image_points, size, K, D, rvecs, tvecs, flags, criteria);
    out.K = cv::Matx33d(K);
    D = D.reshape(1, 1);
    D.convertTo(D, CV_64F);
    out.D.assign(D.ptr<double>(), D.ptr<double>() + std::min<size_t>(5, D.total()));
    for (size_t v = 0; v < rvecs.size(); ++v) {
      out.rvecs.emplace_back(rvecs[v].reshape(1, 3));
      out.tvecs.emplace_back(tvecs[v].reshape(1, 3));
    }
  }
  bool finite = std::isfinite(out.rms_px);
  for (int i = 0; i < 9; ++i) finite = finite && std::isfinite(out.K.val[i]);
  for (double d : out.D) finite = finite && std::isfinite(d);
  if (!finite || !(out.K(0, 0) > 0) || !(out.K(1, 1) > 0)) {
    CV_Error(cv::Error::StsNoConv, "calibration produced non-finite or non-positive intrinsics");
  }
  return out;
}

// The view CALIB_CHECK_COND names: "... Ill-conditioned matrix for input array 3".
std::optional<int> NamedView(const cv::Exception& e) {
  static const std::regex kPattern("input array (\\d+)");
  std::smatch m;
  const std::string msg = e.what();
  if (std::regex_search(msg, m, kPattern)) return std::stoi(m[1].str());
  return std::nullopt;
}

std::string ShortMessage(const cv::Exception& e) {
  return e.err.empty() ? std::string(e.what()) : e.err;
}

// Ray angle of a pixel from the optical axis, radians; the model's limit when beyond it.
double PixelAngle(const Camera& camera, double x, double y) {
  const auto ray = camera.Unproject(Eigen::Vector2d(x, y));
  if (!ray) return camera.fov_deg() / 2.0 / kRadToDeg;
  return Camera::RayAngle(*ray);
}

}  // namespace

absl::Status DetectionOptions::Validate() const {
  if (board_cols < 2 || board_rows < 2) {
    return absl::InvalidArgumentError(absl::StrCat("board needs at least 2 x 2 inner corners, got ",
                                                   board_cols, " x ", board_rows));
  }
  if (upscale_below_px < 0 || downscale_above_px < 0) {
    return absl::InvalidArgumentError("upscale_below_px and downscale_above_px must be >= 0");
  }
  if (downscale_above_px > 0 && upscale_below_px > downscale_above_px) {
    return absl::InvalidArgumentError(absl::StrCat("upscale_below_px (", upscale_below_px,
                                                   ") exceeds downscale_above_px (",
                                                   downscale_above_px, ")"));
  }
  if (!use_sector_detector && !use_classic_detector) {
    return absl::InvalidArgumentError("at least one board detector must be enabled");
  }
  if (max_subpix_half_window_px < 0) {
    return absl::InvalidArgumentError("max_subpix_half_window_px must be >= 0");
  }
  if (!(min_corner_spacing_px >= 0.0)) {
    return absl::InvalidArgumentError("min_corner_spacing_px must be >= 0");
  }
  return absl::OkStatus();
}

absl::Status CalibrationOptions::Validate() const {
  if (absl::Status s = detection.Validate(); !s.ok()) return s;
  if (!(square_mm > 0.0) || !std::isfinite(square_mm)) {
    return absl::InvalidArgumentError(absl::StrCat("square_mm must be > 0, got ", square_mm));
  }
  if (max_iterations < 1) return absl::InvalidArgumentError("max_iterations must be >= 1");
  if (!(epsilon >= 0.0)) return absl::InvalidArgumentError("epsilon must be >= 0");
  if (min_views < 1) return absl::InvalidArgumentError("min_views must be >= 1");
  if (max_dropped_views < 0) return absl::InvalidArgumentError("max_dropped_views must be >= 0");
  if (!(max_rms_px > 0.0)) return absl::InvalidArgumentError("max_rms_px must be > 0");
  if (!(fov_deg >= 0.0 && fov_deg <= 360.0)) {
    return absl::InvalidArgumentError(absl::StrCat("fov_deg must be in [0, 360], got ", fov_deg));
  }
  return absl::OkStatus();
}

std::vector<cv::Point3f> BoardPoints(int board_cols, int board_rows, double square_mm) {
  std::vector<cv::Point3f> points;
  points.reserve(static_cast<size_t>(board_cols) * board_rows);
  for (int r = 0; r < board_rows; ++r) {
    for (int c = 0; c < board_cols; ++c) {
      points.emplace_back(static_cast<float>(c * square_mm), static_cast<float>(r * square_mm),
                          0.0f);
    }
  }
  return points;
}

std::string DetectorName(Detector detector) {
  switch (detector) {
    case Detector::kSector:
      return "sb";
    case Detector::kClassic:
      return "classic";
    case Detector::kNone:
      break;
  }
  return "none";
}

namespace {

// The image at the scales the detectors run at, each made once on demand (a resize of the gray
// image; scale 1 is the image itself).
class ScaledImages {
 public:
  explicit ScaledImages(const cv::Mat& gray) : gray_(gray) {}
  const cv::Mat& At(double scale) {
    cv::Mat& m = scaled_[scale];
    if (m.empty()) {
      if (scale == 1.0) {
        m = gray_;
      } else {
        cv::resize(gray_, m,
                   cv::Size(static_cast<int>(std::lround(gray_.cols * scale)),
                            static_cast<int>(std::lround(gray_.rows * scale))),
                   0, 0, scale > 1.0 ? cv::INTER_LINEAR : cv::INTER_AREA);
      }
    }
    return m;
  }

 private:
  cv::Mat gray_;
  std::map<double, cv::Mat> scaled_;
};

// The classic detector at full size or downscaled (never upscaled: it gains nothing from it),
// then, where it fails, the sector detector, upscaled for small images. Fills *corners at the
// detection scale and out->detector, out->detection_scale; NotFound when neither finds the
// board.
absl::Status FindBoard(const DetectionOptions& options, ScaledImages* images, int long_side,
                       std::vector<cv::Point2f>* corners, DetectedCorners* out) {
  const cv::Size pattern(options.board_cols, options.board_rows);
  double down = 1.0;
  if (options.downscale_above_px > 0 && long_side > options.downscale_above_px) {
    down = static_cast<double>(options.downscale_above_px) / long_side;
  }
  const double up = long_side < options.upscale_below_px
                        ? std::ceil(static_cast<double>(options.upscale_below_px) / long_side)
                        : down;
  if (options.use_classic_detector &&
      cv::findChessboardCorners(images->At(down), pattern, *corners,
                                cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE)) {
    out->detector = Detector::kClassic;
    out->detection_scale = down;
  } else if (options.use_sector_detector &&
             // Plain flags: CALIB_CB_NORMALIZE_IMAGE and CALIB_CB_ACCURACY each lose boards
             // on the blurry PillCam views (8 of 9 found without, 5 and 6 of 9 with).
             cv::findChessboardCornersSB(images->At(up), pattern, *corners, 0)) {
    out->detector = Detector::kSector;
    out->detection_scale = up;
  } else {
    return absl::NotFoundError(absl::StrFormat(
        "no %dx%d board found (%s%s%s)", options.board_cols, options.board_rows,
        options.use_classic_detector ? absl::StrFormat("classic at %.2gx", down) : "",
        options.use_classic_detector && options.use_sector_detector ? ", " : "",
        options.use_sector_detector ? absl::StrFormat("sb at %.2gx", up) : ""));
  }
  if (corners->size() != static_cast<size_t>(pattern.area())) {
    return absl::NotFoundError(absl::StrCat("detector returned ", corners->size(),
                                            " corners instead of ", pattern.area()));
  }
  return absl::OkStatus();
}

// Sub-pixel refinement at full resolution; at the detection scale for an upscaled sector
// detection (its corners are already sub-pixel there, finer than at full size). Brings the
// corners from the detection scale to full-resolution pixels.
void RefineToFullResolution(const DetectionOptions& options, const DetectedCorners& found,
                            ScaledImages* images, std::vector<cv::Point2f>* corners) {
  const double refine_scale = std::max(1.0, found.detection_scale);
  for (cv::Point2f& p : *corners) p = ToScale(p, found.detection_scale, refine_scale);
  const bool refine = options.max_subpix_half_window_px > 0 &&
                      (found.detector == Detector::kClassic || found.detection_scale < 1.0);
  if (refine) {
    RefineSubPix(images->At(refine_scale),
                 static_cast<int>(std::lround(options.max_subpix_half_window_px * refine_scale)),
                 options.board_cols, options.board_rows, *corners);
  }
  for (cv::Point2f& p : *corners) p = ToScale(p, refine_scale, 1.0);
}

}  // namespace

absl::StatusOr<DetectedCorners> DetectBoardCorners(const DetectionOptions& options,
                                                   const cv::Mat& image) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (image.empty() || image.depth() != CV_8U ||
      (image.channels() != 1 && image.channels() != 3 && image.channels() != 4)) {
    return absl::InvalidArgumentError(
        "calibration image must be a non-empty 8-bit gray or BGR image");
  }
  try {
    const cv::Mat gray = ToGray8(image);
    ScaledImages images(gray);
    DetectedCorners out;
    std::vector<cv::Point2f> corners;
    if (absl::Status s =
            FindBoard(options, &images, std::max(gray.cols, gray.rows), &corners, &out);
        !s.ok()) {
      return s;
    }
    RefineToFullResolution(options, out, &images, &corners);
    out.corner_spacing_px = CornerSpacing(corners, options.board_cols, options.board_rows);
    if (out.corner_spacing_px < options.min_corner_spacing_px) {
      return absl::NotFoundError(
          absl::StrFormat("board found but its corners are only %.1f px apart (minimum %.1f px)",
                          out.corner_spacing_px, options.min_corner_spacing_px));
    }
    out.corners_px = std::move(corners);
    return out;
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("board detection failed in OpenCV: ", ShortMessage(e)));
  }
}

namespace {

// The per-view results with the detection's data, and the views that can enter the solver (the
// board found with all its corners, all finite). Counts result->views_detected.
std::vector<int> CandidateViews(const std::vector<ViewInput>& views, int cols, int rows,
                                size_t board_corners, CalibrationResult* result) {
  result->views.resize(views.size());
  std::vector<int> candidates;  // indices into views
  for (size_t i = 0; i < views.size(); ++i) {
    ViewResult& v = result->views[i];
    v.name = views[i].name;
    v.corners_px = views[i].corners_px;
    v.detector = views[i].detector;
    v.detection_scale = views[i].detection_scale;
    v.detected = !views[i].corners_px.empty();
    if (!v.detected) {
      v.rejection = views[i].rejection.empty() ? "board not found" : views[i].rejection;
      continue;
    }
    ++result->views_detected;
    if (v.corners_px.size() != board_corners) {
      v.rejection = absl::StrCat("has ", v.corners_px.size(), " corners, the ", cols, "x", rows,
                                 " board has ", board_corners);
      continue;
    }
    bool finite = true;
    for (const cv::Point2f& p : v.corners_px)
      finite = finite && std::isfinite(p.x) && std::isfinite(p.y);
    if (!finite) {
      v.rejection = "corners are not finite";
      continue;
    }
    candidates.push_back(static_cast<int>(i));
  }
  return candidates;
}

// One calibration over the views `use`: the default start, then (kannala_brandt, a failure
// that names no view) the staged one. An RMS above max_rms_px counts as failed. Throws the
// first failure's cv::Exception; counts *solver_runs.
SolverOutput SolveViews(const CalibrationOptions& options, cv::Size image_size,
                        const std::vector<cv::Point3f>& board, const std::vector<ViewInput>& views,
                        const std::vector<int>& use, int* solver_runs) {
  std::vector<std::vector<cv::Point3f>> obj(use.size(), board);
  std::vector<std::vector<cv::Point2f>> img;
  img.reserve(use.size());
  for (int i : use) img.push_back(views[i].corners_px);
  auto attempt = [&](bool staged) {
    ++*solver_runs;
    SolverOutput out = RunSolver(options, image_size, obj, img, staged);
    out.staged = staged;
    if (out.rms_px > options.max_rms_px) {
      CV_Error(cv::Error::StsNoConv,
               absl::StrFormat("the solver converged to RMS %.1f px (> max_rms_px %.1f)",
                               out.rms_px, options.max_rms_px));
    }
    return out;
  };
  try {
    return attempt(false);
  } catch (const cv::Exception& first) {
    if (options.model != CameraModel::kKannalaBrandt || NamedView(first)) throw;
    try {
      return attempt(true);
    } catch (const cv::Exception&) {
      throw first;
    }
  }
}

// Solves over *candidates, dropping the view that makes the solver fail (the one
// CALIB_CHECK_COND names, else the one whose removal lets it succeed with the lowest RMS) and
// trying again, at most max_dropped_views times. A dropped view's rejection says why.
absl::StatusOr<SolverOutput> SolveDroppingViews(
    const CalibrationOptions& options, cv::Size image_size, const std::vector<cv::Point3f>& board,
    const std::vector<ViewInput>& views, std::vector<int>* candidates, CalibrationResult* result) {
  auto solve = [&](const std::vector<int>& use) {
    return SolveViews(options, image_size, board, views, use, &result->solver_runs);
  };
  int dropped = 0;
  while (true) {
    if (static_cast<int>(candidates->size()) < options.min_views) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "calibration needs at least %d views with the %dx%d board; %d of %d detected, %d "
          "usable after dropping %d",
          options.min_views, options.detection.board_cols, options.detection.board_rows,
          result->views_detected, static_cast<int>(views.size()),
          static_cast<int>(candidates->size()), dropped));
    }
    try {
      return solve(*candidates);
    } catch (const cv::Exception& e) {
      const std::optional<int> named = NamedView(e);
      if (dropped >= options.max_dropped_views) {
        return absl::InternalError(absl::StrCat("calibration still fails after dropping ", dropped,
                                                " views: ", ShortMessage(e)));
      }
      int drop_pos = -1;
      std::string why;
      if (named && *named >= 0 && *named < static_cast<int>(candidates->size())) {
        drop_pos = *named;
        why = absl::StrCat("dropped: ill-conditioned pose (", ShortMessage(e), ")");
      } else {
        // Leave one out: the view whose removal lets the solver succeed with the lowest RMS.
        double best_rms = std::numeric_limits<double>::infinity();
        for (size_t k = 0; k < candidates->size(); ++k) {
          std::vector<int> rest = *candidates;
          rest.erase(rest.begin() + static_cast<std::ptrdiff_t>(k));
          if (static_cast<int>(rest.size()) < options.min_views) break;
          try {
            const SolverOutput trial = solve(rest);
            if (trial.rms_px < best_rms) {
              best_rms = trial.rms_px;
              drop_pos = static_cast<int>(k);
            }
          } catch (const cv::Exception&) {
          }
        }
        if (drop_pos < 0) {
          return absl::InternalError(absl::StrCat(
              "calibration fails and no single view's removal fixes it: ", ShortMessage(e)));
        }
        why = absl::StrCat("dropped: the solver fails with this view (", ShortMessage(e), ")");
      }
      result->views[(*candidates)[drop_pos]].rejection = why;
      candidates->erase(candidates->begin() + drop_pos);
      ++dropped;
    }
  }
}

// Each used view's pose and reprojection errors (RMS and largest, px); returns the largest ray
// angle of an observed corner under `model`, rad.
double MeasureViews(const CalibrationOptions& options, const SolverOutput& solved,
                    const Camera& model, const std::vector<cv::Point3f>& board,
                    const std::vector<int>& candidates, CalibrationResult* result) {
  double max_observed_rad = 0.0;
  const cv::Mat K(solved.K);
  for (size_t k = 0; k < candidates.size(); ++k) {
    ViewResult& v = result->views[candidates[k]];
    v.used = true;
    v.rvec = solved.rvecs[k];
    v.tvec_mm = solved.tvecs[k];
    std::vector<cv::Point2d> projected;
    const std::vector<cv::Point3d> obj(board.begin(), board.end());
    if (options.model == CameraModel::kKannalaBrandt) {
      cv::fisheye::projectPoints(obj, projected, v.rvec, v.tvec_mm, K, solved.D);
    } else {
      cv::projectPoints(obj, v.rvec, v.tvec_mm, K, solved.D, projected);
    }
    double sum_sq = 0.0;
    for (size_t j = 0; j < board.size(); ++j) {
      const cv::Point2d d = projected[j] - cv::Point2d(v.corners_px[j]);
      const double e2 = d.dot(d);
      sum_sq += e2;
      v.max_error_px = std::max(v.max_error_px, std::sqrt(e2));
      max_observed_rad =
          std::max(max_observed_rad, PixelAngle(model, v.corners_px[j].x, v.corners_px[j].y));
    }
    v.rms_px = std::sqrt(sum_sq / static_cast<double>(board.size()));
  }
  return max_observed_rad;
}

// The field of view of `model` (2 x the ray angle): across the width and height through the
// principal point and across the image diagonal, deg.
void FieldOfView(const Camera& model, cv::Size image_size, const cv::Matx33d& K,
                 CalibrationResult* result) {
  const double w = image_size.width - 1.0, h = image_size.height - 1.0;
  const double cx = K(0, 2), cy = K(1, 2);
  auto angle = [&](double x, double y) { return PixelAngle(model, x, y); };
  result->fov_horizontal_deg = (angle(0, cy) + angle(w, cy)) * kRadToDeg;
  result->fov_vertical_deg = (angle(cx, 0) + angle(cx, h)) * kRadToDeg;
  result->fov_diagonal_deg =
      std::max(angle(0, 0) + angle(w, h), angle(w, 0) + angle(0, h)) * kRadToDeg;
}

}  // namespace

absl::StatusOr<CalibrationResult> CalibrateFromCorners(const CalibrationOptions& options,
                                                       cv::Size image_size,
                                                       const std::vector<ViewInput>& views) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (image_size.width <= 0 || image_size.height <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("image size must be positive, got ",
                                                   image_size.width, " x ", image_size.height));
  }
  const int cols = options.detection.board_cols, rows = options.detection.board_rows;
  const std::vector<cv::Point3f> board = BoardPoints(cols, rows, options.square_mm);

  CalibrationResult result;
  std::vector<int> candidates = CandidateViews(views, cols, rows, board.size(), &result);
  absl::StatusOr<SolverOutput> solved =
      SolveDroppingViews(options, image_size, board, views, &candidates, &result);
  if (!solved.ok()) return solved.status();

  // Camera, per-view poses and errors, field of view.
  const SolverOutput& s = *solved;
  absl::StatusOr<Camera> camera =
      Camera::Create(options.model, image_size.width, image_size.height, s.K(0, 0), s.K(1, 1),
                     s.K(0, 2), s.K(1, 2), s.D, options.fov_deg);
  if (!camera.ok()) {
    return absl::InternalError(
        absl::StrCat("calibration result is not a valid camera: ", camera.status().message()));
  }
  result.camera = *camera;
  result.rms_px = s.rms_px;
  result.staged_init = s.staged;
  result.views_used = static_cast<int>(candidates.size());
  // The model alone, without the fov_deg option, for the field-of-view estimates.
  const Camera model = *Camera::Create(options.model, image_size.width, image_size.height,
                                       s.K(0, 0), s.K(1, 1), s.K(0, 2), s.K(1, 2), s.D);
  double max_observed_rad = 0.0;
  try {
    max_observed_rad = MeasureViews(options, s, model, board, candidates, &result);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("reprojection failed in OpenCV: ", ShortMessage(e)));
  }
  FieldOfView(model, image_size, s.K, &result);
  result.fov_observed_deg = 2.0 * max_observed_rad * kRadToDeg;
  return result;
}

absl::StatusOr<CalibrationResult> CalibrateFisheye(const CalibrationOptions& options,
                                                   const std::vector<CalibrationImage>& images) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (images.empty()) return absl::InvalidArgumentError("no calibration images");
  const cv::Size size = images.front().image.size();
  std::vector<ViewInput> views(images.size());
  for (size_t i = 0; i < images.size(); ++i) {
    views[i].name = images[i].name;
    if (images[i].image.size() != size) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "%s is %d x %d but %s is %d x %d: all calibration images must have one size",
          images[i].name, images[i].image.cols, images[i].image.rows, images.front().name,
          size.width, size.height));
    }
    absl::StatusOr<DetectedCorners> found = DetectBoardCorners(options.detection, images[i].image);
    if (found.ok()) {
      views[i].corners_px = std::move(found->corners_px);
      views[i].detector = found->detector;
      views[i].detection_scale = found->detection_scale;
    } else if (absl::IsNotFound(found.status())) {
      views[i].rejection = std::string(found.status().message());
    } else {
      return absl::Status(found.status().code(),
                          absl::StrCat(images[i].name, ": ", found.status().message()));
    }
  }
  return CalibrateFromCorners(options, size, views);
}

absl::StatusOr<std::vector<CalibrationImage>> ReadCalibrationImages(
    const std::string& glob_or_dir) {
  std::vector<std::string> files;
  std::error_code ec;
  if (fs::is_directory(glob_or_dir, ec)) {
    for (const fs::directory_entry& e : fs::directory_iterator(glob_or_dir, ec)) {
      if (!e.is_regular_file()) continue;
      const std::string ext = absl::AsciiStrToLower(e.path().extension().string());
      if (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".bmp" || ext == ".tif" ||
          ext == ".tiff") {
        files.push_back(e.path().string());
      }
    }
    if (ec) {
      return absl::InvalidArgumentError(
          absl::StrCat(glob_or_dir, ": cannot list the folder: ", ec.message()));
    }
  } else {
    try {
      std::vector<cv::String> found;
      cv::glob(glob_or_dir, found, false);
      files.assign(found.begin(), found.end());
    } catch (const cv::Exception& e) {
      return absl::NotFoundError(
          absl::StrCat(glob_or_dir, ": not a folder and no file matches: ", ShortMessage(e)));
    }
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) {
    return absl::NotFoundError(absl::StrCat(glob_or_dir, ": no calibration images found"));
  }
  std::vector<CalibrationImage> images;
  images.reserve(files.size());
  for (const std::string& f : files) {
    cv::Mat image;
    try {
      image = cv::imread(f, cv::IMREAD_GRAYSCALE);
    } catch (const cv::Exception& e) {
      return absl::InvalidArgumentError(absl::StrCat(f, ": cannot decode: ", ShortMessage(e)));
    }
    if (image.empty())
      return absl::InvalidArgumentError(absl::StrCat(f, ": cannot decode the image"));
    images.push_back({fs::path(f).filename().string(), std::move(image)});
  }
  return images;
}

std::string CalibrationResult::Report() const {
  std::string out;
  for (const ViewResult& v : views) {
    if (v.used) {
      absl::StrAppendFormat(&out, "  %-32s used      rms %.3f px, max %.3f px", v.name, v.rms_px,
                            v.max_error_px);
      if (v.detector != Detector::kNone) {
        absl::StrAppendFormat(&out, " (%s at %.2gx)", DetectorName(v.detector), v.detection_scale);
      }
      out += "\n";
    } else {
      absl::StrAppendFormat(&out, "  %-32s %-9s %s\n", v.name, v.detected ? "rejected" : "no board",
                            v.rejection);
    }
  }
  absl::StrAppendFormat(&out,
                        "%d of %zu views detected, %d used; RMS %.3f px (%d solver run%s%s)\n",
                        views_detected, views.size(), views_used, rms_px, solver_runs,
                        solver_runs == 1 ? "" : "s", staged_init ? ", staged start" : "");
  absl::StrAppendFormat(&out, "%s %d x %d: fx %.3f fy %.3f cx %.3f cy %.3f px; D =",
                        CameraModelName(camera.model()), camera.width_px(), camera.height_px(),
                        camera.fx_px(), camera.fy_px(), camera.cx_px(), camera.cy_px());
  for (double d : camera.distortion()) absl::StrAppendFormat(&out, " %.6g", d);
  absl::StrAppendFormat(&out,
                        "\nfield of view: %.1f deg horizontal, %.1f vertical, %.1f diagonal; the "
                        "board covers %.1f deg\n",
                        fov_horizontal_deg, fov_vertical_deg, fov_diagonal_deg, fov_observed_deg);
  return out;
}

}  // namespace haustra::calib
