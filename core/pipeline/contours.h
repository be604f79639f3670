// Step 2 of Xu et al.'s BAM (Sec. 2.2, Eq. 3): fold contours, grouped into rings around the
// lumen centre o.
//
// 1. Edges: Canny on the log-compressed, Gaussian-smoothed image, its hysteresis thresholds
//    taken from the image's own gradient statistics (a quantile of the Sobel magnitude over
//    valid pixels, with a floor), so they follow the contrast and noise of each frame (JPEG
//    frames, real tissue). Pixels near the mask's rim or the image border are dropped.
// 2. Polarity and orientation. The fold edges we keep are the *ridge* edges: the occluding
//    crest of a fold, bright, against the darker shadowed band just beyond it (toward the
//    lumen). Going away from o the gray rises across that edge, so its gradient points away
//    from o. It is the sharpest edge of a fold (an occlusion boundary, lit by the light at the
//    lens), and it is where the fold's depth is read (step 4). The opposite edge of the shadow
//    band is a gradual rise onto the next fold's face, weaker and less well localised; keeping
//    both polarities would also put two contours on every fold. Edge pixels whose gradient
//    points toward o, or turns more than max_edge_radial_angle_deg away from the outward
//    radial direction (edges running toward o rather than around it), are dropped.
// 3. Segments: components of the kept edge pixels (pixels at most 2 px apart are connected,
//    bridging the 1 px breaks of Canny's non-maximum suppression); those shorter than
//    min_edge_length_px are dropped ("tiny ones"). Each segment is described in polar
//    coordinates around o: radius as a function of azimuth.
// 4. Grouping (Eq. 3). Start from the segment nearest o (l1). Among the endpoints of the other
//    segments, take the nearest p2 to an endpoint p1 of the growing chain (extending it in
//    azimuth, on either side) for which
//        d(p1, p2) / lambda * p + max(theta0, theta1, theta2) / theta_m * (1 - p) < 1
//    theta0 = angle p1-o-p2 (the azimuth gap). theta1, theta2 = angles of the tangents at p1
//    and p2 to the chord p1 p2. (Read literally, "the angle of p1o and the tangent at p1" is
//    90 deg for every fold concentric with o, which no theta_m < 90 deg would accept; we take
//    the angle that measures whether the join continues the edges smoothly.) The endpoints are
//    joined smoothly: the radius is interpolated over the gap with a cubic Hermite in azimuth
//    that matches the radius and its slope at both ends. The chain's own two ends are a
//    candidate too: joining them closes the ring. Repeat until closed or no candidate passes;
//    then the next fold starts from the nearest remaining segment.
//    A join must also be radially consistent (max_join_radius_dev): the radius across the gap
//    changes no more than the ends' slopes predict, so a chain does not hop between folds.
// 5. A chain that closes is a ring (closed = true). One that does not but covers at least
//    min_partial_coverage_deg of azimuth, with a smooth radius profile (max_partial_roughness),
//    is an honest partial (closed = false); less is dropped.
// 6. Level-set rings (ContourOptions::level_set_rings): the outlines of the nested dark
//    regions around o that hold still over many gray levels and then spill past a crest, each
//    a closed ring where no closed chain follows the same edge; they replace the partial
//    chains that follow them.
// 7. Doubled edges: a partial that runs alongside a closed ring with the gray rising all the
//    way from the one to the other is the ring's own step seen twice (a shading ramp on the
//    fold's face ends in a second, weaker edge); between two folds' ridges the gray falls
//    (ContourOptions::doubled_edge_max_gap_fraction).
//
// Pure function of its inputs (no randomness, no state).
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pipeline/types.h"

namespace haustra {

struct FoldContour2d {
  // Ordered by increasing azimuth atan2(y - o_y, x - o_x) around the lumen centre o (clockwise
  // on screen, y down), resampled at ContourOptions::resample_step_px.
  std::vector<Eigen::Vector2d> points_px;
  bool closed = false;  // a ring around the lumen; false = partial fold
};

struct ContourOptions {
  // Edges are found on the log-compressed image L = 255 ln(1 + g / k) / ln(1 + 255 / k), k this
  // offset in gray levels; 0 = on the gray image itself. Light falls as 1 / d^2: the far folds
  // near the lumen have the same relative contrast as the near ones but a tenth of the gray
  // difference; the log makes an edge's strength depend on the ratio across it.
  double log_offset_gray = 64.0;
  // Gaussian smoothing before Canny, px. 0 = auto: shorter image side / 240, at least 1 px.
  double gaussian_sigma_px = 0.0;
  // Canny high threshold = this quantile of the Sobel L1 gradient magnitude over valid pixels
  // (0..1), unless canny_high is set.
  double canny_high_quantile = 0.85;
  // Canny low threshold = this fraction of the high threshold (0..1].
  double canny_low_ratio = 0.4;
  // Floor on the automatic high threshold, given as the height of the smallest step edge (in
  // the compressed image's gray levels) that reaches it after the Gaussian: the floor is
  // 8 step / (sqrt(2 pi) sigma) in Sobel L1 units (a 3x3 Sobel is 8 x the derivative), so it
  // means the same at every resolution. Keeps a flat, noisy frame edge-free.
  double canny_min_step_gray = 8.0;
  // Explicit Canny thresholds, Sobel L1 units; 0 = automatic (above).
  double canny_low = 0.0;
  double canny_high = 0.0;
  // Segments with fewer pixels than this are dropped, px. 0 = auto: shorter side / 32, >= 6.
  double min_edge_length_px = 0.0;
  // Keep only ridge edges (gradient pointing away from o). false = both polarities.
  bool ridge_polarity_only = true;
  // Largest angle between an edge pixel's gradient and the radial direction from o, deg
  // (0..90). Edges running toward o rather than around it are dropped.
  double max_edge_radial_angle_deg = 45.0;
  // Eq. 3 lambda: the distance scale of a join, px. 0 = auto: shorter side / 10.
  double lambda_px = 0.0;
  // Eq. 3 theta_m: the angle scale of a join, deg (0..180).
  double theta_m_deg = 45.0;
  // Eq. 3 p: weight of distance against angle (0..1).
  double p_weight = 0.5;
  // Length of chain end used for the end tangent and radius slope, px. 0 = auto: lambda / 3,
  // at least 5 px.
  double tangent_window_px = 0.0;
  // Largest azimuth overlap accepted at a join (doubled edges of one fold), deg.
  double max_overlap_deg = 6.0;
  // Radial consistency of a join: the radius at p2 must agree with the radius at p1 (or with
  // the radius extrapolated from either end along its slope dr/dtheta, whichever agrees best)
  // within this fraction of the larger radius (+ the chord noise floor 1.5 sigma + 2 px).
  // Stops a chain hopping from one fold to its neighbour (thin folds between larger ones).
  // 0 = off (Eq. 3 only).
  double max_join_radius_dev = 0.25;
  // A partial chain (not closed) is dropped when its radius profile around o is not smooth:
  // the RMS residual of r(theta) from a least-squares fit c0 + c1 cos + s1 sin + c2 cos 2theta
  // + s2 sin 2theta (an ellipse-like ring seen off-centre), as a fraction of its mean radius,
  // exceeds this. Shading and texture edges chained into a partial are ragged. 0 = off.
  double max_partial_roughness = 0.08;
  // Output point spacing along each contour, px.
  double resample_step_px = 2.0;
  // A chain that does not close is kept as a partial fold if it covers at least this, deg.
  double min_partial_coverage_deg = 90.0;
  // Edge pixels closer than this to an invalid pixel or the image border are dropped (the
  // fisheye mask's rim is a strong edge), px. 0 = auto: 2 x sigma + 2.
  double mask_margin_px = 0.0;
  // Edge pixels closer than this to o are dropped, px.
  double min_radius_px = 3.0;
  // Step 6, level-set rings (see above): on, or the Canny chains alone.
  bool level_set_rings = true;
  // The level step of the regions' stability, gray levels of the smoothed log image, [1, 32].
  double level_delta_gray = 4.0;
  // Largest relative growth (A(l + delta) - A(l - delta)) / A(l) of a ring's region, (0, 4].
  double level_max_variation = 0.25;
  // Smallest ring, equivalent radius as a fraction of the shorter image side, [0, 0.5).
  double level_min_radius_fraction = 0.02;
  // Least fraction of a ring's azimuth bins with an edge (the gradient at the Canny low
  // threshold) at the ring, [0, 1].
  double level_min_support = 0.9;
  // Chains with half of their points within this of a level-set ring are that ring (dropped);
  // rings closer than max(this, 8 % of the radius) to a stabler ring are dropped, px, >= 0.
  double level_duplicate_px = 3.0;
  // A fold's crest holds the region back until the level passes the crest, and then the region
  // spills into the shadow behind it; an iso-line of the wall's shading (the near wall brightening
  // towards the rim) is stable for a while but never spills. Where a ring's region has grown by
  // level_max_variation (the end of its plateau, the crest's top), it must grow by
  // level_min_spill (area ratio, [1, 16]) within level_spill_gray levels more ([0, 64]; 0 =
  // off), before it reaches the rim.
  int level_spill_gray = 16;
  double level_min_spill = 1.5;
  // Step 7, doubled edges. A fold's ridge is a step up going away from o, and two folds' ridges
  // have a fall between them (the inner fold's crest, then the wall behind the outer one). A
  // partial contour with at least half of its points within doubled_edge_max_gap_fraction of a
  // closed ring's radius about o ((0, 1); 0 = off), where the smoothed log image rises along
  // the ray from the one to the other without falling by doubled_edge_min_dip_gray ([0, 64]
  // gray levels) below its running maximum, is a second edge of that ring's step (a shading
  // ramp on the fold's face) and is dropped.
  double doubled_edge_max_gap_fraction = 0.2;
  double doubled_edge_min_dip_gray = 4.0;
  // Working resolution: an image whose longer side exceeds this is area-downsampled by the
  // factor that brings it to this, px, and steps 1-7 run there; the contours come back in input
  // pixels, resampled at resample_step_px input pixels. The automatic scales above follow the
  // working image's size, so a fold's edge is found the same at any input resolution, and the
  // explicit px options (min_radius_px, level_duplicate_px and those set by hand) are working
  // pixels. 0 = the input resolution.
  int working_max_side_px = 480;

  absl::Status Validate() const;
};

// Diagnostics of one ExtractFoldContours call.
struct ContourSummary {
  double canny_low = 0.0;  // thresholds used, Sobel L1 units
  double canny_high = 0.0;
  int edge_pixels = 0;  // Canny output within the valid area
  int kept_pixels = 0;  // after the polarity / orientation filter
  int segments = 0;     // components long enough
  int chains = 0;       // chains grown (kept or dropped)
  int joins = 0;        // Eq. 3 joins made (closing joins included)
  int level_rings = 0;  // step 6's rings
};

// gray: CV_8UC1; valid_mask: CV_8UC1 of the same size, nonzero = valid (empty = all valid).
// Returns the folds sorted by mean distance to the lumen centre, ascending (innermost =
// farthest fold first). No lumen (lumen.found == false) gives an empty list, not an error.
absl::StatusOr<std::vector<FoldContour2d>> ExtractFoldContours(const cv::Mat& gray,
                                                               const cv::Mat& valid_mask,
                                                               const Lumen& lumen,
                                                               const ContourOptions& options);
// The same, also filling *summary (may be null).
absl::StatusOr<std::vector<FoldContour2d>> ExtractFoldContours(const cv::Mat& gray,
                                                               const cv::Mat& valid_mask,
                                                               const Lumen& lumen,
                                                               const ContourOptions& options,
                                                               ContourSummary* summary);

}  // namespace haustra
