// Camera calibration from checkerboard views: the Kannala-Brandt fisheye model of cv::fisheye
// (as Koulaouzidis et al. calibrate the PillCam SB3) or OpenCV's pinhole model.
//
//   DetectBoardCorners    one image -> the board's inner corners, sub-pixel, at full resolution
//   CalibrateFromCorners  corner sets of several views -> Camera, RMS, per-view results
//   CalibrateFisheye      both in a row over a list of images
//
// OpenCV does the work (cv::findChessboardCornersSB / cv::findChessboardCorners +
// cv::cornerSubPix, cv::fisheye::calibrate, cv::calibrateCamera); this module chooses the
// scales, drops the views that make the solver fail and says why, and turns the result into the
// project's Camera. No exception leaves it: cv::Exception becomes an absl::Status.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"

namespace haustra::calib {

// How the board is found in one image.
struct DetectionOptions {
  // Inner corners of the board along a row (cols) and a column (rows): "7x6" = 7 x 6.
  int board_cols = 7;
  int board_rows = 6;
  // The classic cv::findChessboardCorners (adaptive threshold) runs first: fast, and what the
  // reference calibrations of the shared sets used. Where it fails, the sector-based
  // cv::findChessboardCornersSB (robust to blur and strong distortion) tries.
  bool use_classic_detector = true;
  bool use_sector_detector = true;
  // Images whose longer side is below this are upscaled by an integer factor for the sector
  // detector: it needs squares of several pixels (the PillCam's 256 x 256 boards are found at
  // 2x). Corners are brought back to the original pixel frame.
  int upscale_below_px = 400;
  // Images whose longer side is above this are downscaled for detection (speed: the detectors
  // take several times longer on a 1000 x 750 view); corners are then refined at full
  // resolution with cv::cornerSubPix. 0 = never downscale.
  int downscale_above_px = 640;
  // cv::cornerSubPix half window at full resolution, px: at most this, and never more than
  // 0.4 x the shortest distance between neighbouring corners (a window must not reach the next
  // corner). Applied to classic detections, and to sector detections made on a downscaled
  // image (an upscaled sector detection is already sub-pixel). 0 = no refinement.
  int max_subpix_half_window_px = 5;
  // Images whose board is found with fewer pixels than this between neighbouring corners are
  // rejected (corners that close cannot be localised): px at full resolution.
  double min_corner_spacing_px = 3.0;

  absl::Status Validate() const;
};

struct CalibrationOptions {
  DetectionOptions detection;
  // Side of one board square, mm. Only the extrinsics (tvec) depend on it.
  double square_mm = 2.0;
  CameraModel model = CameraModel::kKannalaBrandt;
  // kannala_brandt: cv::fisheye::CALIB_FIX_SKEW (alpha = 0, square pixels' axes).
  bool fix_skew = true;
  // kannala_brandt: cv::fisheye::CALIB_RECOMPUTE_EXTRINSIC (re-estimate each view's pose after
  // every intrinsic update; needed for convergence on wide-angle views).
  bool recompute_extrinsic = true;
  // kannala_brandt: cv::fisheye::CALIB_CHECK_COND: the solver throws on a view whose pose
  // Jacobian is ill-conditioned and names it; that view is then dropped (see max_dropped_views).
  bool check_conditioning = false;
  // Keep the principal point at the image centre ((w - 1) / 2, (h - 1) / 2):
  // fisheye / pinhole CALIB_FIX_PRINCIPAL_POINT.
  bool fix_principal_point = false;
  // pinhole: estimate k3 as well (else CALIB_FIX_K3: D = k1 k2 p1 p2 0).
  bool pinhole_k3 = false;
  // Solver stop: at most this many iterations, or a parameter change below epsilon.
  int max_iterations = 100;
  double epsilon = 1e-10;
  // Fewest views a calibration may rest on (after dropping); fewer is FailedPrecondition.
  int min_views = 3;
  // A solve that ends with an RMS above this, px, counts as failed (cv::fisheye can converge
  // to nonsense from its default start: the GoPro set's own published attempt ended at 190 px).
  double max_rms_px = 3.0;
  // Most views that may be dropped for making the solver fail before giving up.
  int max_dropped_views = 8;
  // Usable field of view written into the Camera (camera.yaml fov_deg), degrees; 0 = none
  // (the model's own limit). CalibrationResult always carries an estimate either way.
  double fov_deg = 0.0;

  absl::Status Validate() const;
};

// The board's corners in board coordinates, mm: row-major (x along a row), z = 0, in the
// order the detectors return them.
std::vector<cv::Point3f> BoardPoints(int board_cols, int board_rows, double square_mm);

enum class Detector { kNone, kSector, kClassic };
std::string DetectorName(Detector detector);

struct DetectedCorners {
  std::vector<cv::Point2f> corners_px;  // board_cols x board_rows, full-resolution pixels
  Detector detector = Detector::kNone;
  double detection_scale = 1.0;    // image scale the detector ran at (2 = upscaled 2x)
  double corner_spacing_px = 0.0;  // shortest distance between neighbouring corners
};

// Finds the board in one image (8-bit gray or BGR/BGRA). NotFound when neither detector finds
// all the corners, InvalidArgument for an unusable image or bad options.
absl::StatusOr<DetectedCorners> DetectBoardCorners(const DetectionOptions& options,
                                                   const cv::Mat& image);

// One view handed to the calibration.
struct ViewInput {
  std::string name;                     // file name or label, used in the messages
  std::vector<cv::Point2f> corners_px;  // empty = board not found in this view
  std::string rejection;                // why corners_px is empty (detection message)
  Detector detector = Detector::kNone;  // carried into ViewResult for the report
  double detection_scale = 1.0;
};

struct ViewResult {
  std::string name;
  bool detected = false;  // the board was found
  bool used = false;      // the view is part of the final calibration
  // Why the view is not used: detection failure, or "dropped: ..." for a view the solver
  // could not take. Empty for a used view.
  std::string rejection;
  Detector detector = Detector::kNone;
  double detection_scale = 1.0;
  std::vector<cv::Point2f> corners_px;
  // Used views: the board's pose (cam_from_board, Rodrigues vector and translation in mm) and
  // the RMS distance between the observed and reprojected corners, px.
  cv::Vec3d rvec{0, 0, 0};
  cv::Vec3d tvec_mm{0, 0, 0};
  double rms_px = 0.0;
  double max_error_px = 0.0;
};

struct CalibrationResult {
  Camera camera;
  // RMS distance between observed and reprojected corners over all used views, px (the value
  // cv::fisheye::calibrate / cv::calibrateCamera return).
  double rms_px = 0.0;
  std::vector<ViewResult> views;  // one per input view, in input order
  int views_detected = 0;
  int views_used = 0;
  // Field of view estimates, degrees (2 x the ray angle): across the image diagonal, width and
  // height through the principal point (clipped to the model's monotonic range), and the cone
  // the detected corners actually cover (beyond it the distortion is extrapolated).
  double fov_diagonal_deg = 0.0;
  double fov_horizontal_deg = 0.0;
  double fov_vertical_deg = 0.0;
  double fov_observed_deg = 0.0;
  int solver_runs = 0;  // calibrations run (1 + retries after failures)
  // kannala_brandt: the final solve failed from cv::fisheye's default start and succeeded
  // staged (k1 k2 first, then all four from there). Views are dropped only when both fail.
  bool staged_init = false;

  // Human-readable lines: one per view and the intrinsics (Ceres's BriefReport style).
  std::string Report() const;
};

// Calibrates from corner sets. image_size is the full-resolution size of every view. Views
// without corners are carried into the result as not detected. When the solver throws, the
// view it names (CALIB_CHECK_COND) is dropped; an unnamed failure (or an RMS above
// max_rms_px) is first retried with a staged start (see CalibrationResult::staged_init), and
// when that fails too, the view whose leave-one-out run succeeds with the lowest RMS is
// dropped, and the solver runs again.
absl::StatusOr<CalibrationResult> CalibrateFromCorners(const CalibrationOptions& options,
                                                       cv::Size image_size,
                                                       const std::vector<ViewInput>& views);

struct CalibrationImage {
  std::string name;
  cv::Mat image;  // 8-bit gray or BGR; all of the same size
};

// DetectBoardCorners on every image, then CalibrateFromCorners.
absl::StatusOr<CalibrationResult> CalibrateFisheye(const CalibrationOptions& options,
                                                   const std::vector<CalibrationImage>& images);

// Reads calibration images: a folder (its .png/.jpg/.jpeg/.bmp/.tif/.tiff files, sorted by
// name) or a glob pattern ("dir/*.jpg"). Error when nothing matches or a file does not decode.
absl::StatusOr<std::vector<CalibrationImage>> ReadCalibrationImages(const std::string& glob_or_dir);

}  // namespace haustra::calib
