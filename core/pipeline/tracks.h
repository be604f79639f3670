// Sparse feature tracks for the camera motion: corners (cv::goodFeaturesToTrack) detected in a
// reference frame inside the camera's valid image and carried frame to frame by pyramidal
// Lucas-Kanade (cv::calcOpticalFlowPyrLK) with a forward-backward check. Every step is a small
// baseline, so a track's reference->target displacement does not carry the systematic error
// that a dense flow from the reference straight to a far target grows with the baseline.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "core/common/camera.h"
#include "core/common/geometry.h"

namespace haustra {

// I / Gaussian(I, sigma) (sigma = sigma_fraction x min(width, height); I + 1 so that black stays
// finite) as CV_8UC1, ratio 1 -> 128 (contrast of +-100 % fits). sigma_fraction <= 0 returns
// the input. At large sigma the Gaussian runs on a copy downsampled to ~6 px per sigma.
cv::Mat NormaliseShading(const cv::Mat& gray, double sigma_fraction);

struct TrackOptions {
  // Corners detected in a reference (cv::goodFeaturesToTrack).
  int max_features = 150;
  double quality_level = 0.02;
  // Smallest distance between corners, fraction of min(width, height).
  double min_distance_fraction = 0.025;
  // Corners this far (fraction of min(width, height)) inside the valid image only.
  double border_fraction = 0.03;
  // Pixels at or above this grey level (specular highlights, which move with the light) and
  // their surroundings are not used.
  int saturation_level = 250;
  // Lucas-Kanade window (fraction of min(width, height), at least 9 px) and pyramid levels.
  double window_fraction = 0.05;
  int pyramid_levels = 3;
  // Forward-backward check: a step whose backward track misses its start by more than this
  // (pixels) drops the track.
  double max_forward_backward_px = 0.3;
  // After the frame-to-frame step, each track is re-registered against the reference itself
  // (Lucas-Kanade from the reference, started at the chained position, this many pyramid
  // levels; 0 = on the full image only): the chained steps' random errors then do not add up.
  // < 0 = no re-registration.
  int reference_refine_levels = 0;
  // Tracking image: the grey image divided by its local mean (Gaussian of this sigma, fraction
  // of min(width, height)), i.e. the texture without the smooth shading of the near light,
  // which changes with the light's distance as the camera moves. 0 = the grey image itself.
  double shading_sigma_fraction = 0.03;
  absl::Status Validate() const;
};

class FeatureTracks {
 public:
  explicit FeatureTracks(TrackOptions options = {}) : options_(options) {}
  // New reference: detects the corners (valid_mask: CV_8UC1, nonzero = usable).
  void Reset(const cv::Mat& gray, const cv::Mat& valid_mask);
  // Carries the live tracks into the next frame (same size as the reference).
  void Track(const cv::Mat& gray);
  // The image the tracks are carried on (see TrackOptions::shading_sigma_fraction).
  cv::Mat TrackingImage(const cv::Mat& gray) const;
  // Live tracks: their pixel in the reference and in the last tracked frame.
  const std::vector<cv::Point2f>& reference_px() const { return reference_px_; }
  const std::vector<cv::Point2f>& current_px() const { return current_px_; }
  int size() const { return static_cast<int>(current_px_.size()); }
  // Unit rays of the live tracks (reference, current); tracks that do not unproject are skipped.
  void Rays(const Camera& camera, Points3d* reference_rays, Points3d* current_rays) const;

 private:
  TrackOptions options_;
  cv::Mat mask_;
  cv::Mat previous_gray_, reference_gray_;
  std::vector<cv::Point2f> reference_px_, current_px_;
};

}  // namespace haustra
