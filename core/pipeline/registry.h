// Stage 6 of Xu et al. (Sec. 3): the fold-contour label registry of a session. The reference
// frame's contours get labels 0#, 1#, ...; a target contour onto which the reference->target flow
// carries a reference contour takes that contour's label (mean distance of the flow-warped
// reference points to the target contour below a threshold, one-to-one). A target contour that
// matches no reference contour is matched to the previous frame's contours (small frame-to-frame
// motion) so that a fold that appeared after the reference keeps one label; otherwise it gets a
// new label. Labels not seen for a while retire.
#pragma once

#include <cstdint>
#include <map>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pipeline/flow_field.h"

namespace haustra {

// A labelled 2D contour (points in order around the lumen).
struct LabelledContour2d {
  int label = -1;
  std::vector<Eigen::Vector2d> points_px;
};

struct RegistryOptions {
  // A reference contour carried by the flow matches a target contour when the mean distance of
  // its warped points (those that overlap the target) to the target contour is below this, as a
  // fraction of min(width, height) (0.0125 = 4 px at 320 x 320).
  double max_mean_distance_fraction = 0.0125;
  // Points farther than this multiple of the threshold do not overlap the target contour.
  double overlap_distance_factor = 2.5;
  // At least this fraction of the shorter of the two contours must overlap.
  double min_overlap_fraction = 0.4;
  // Previous-frame matching (for labels born after the reference): threshold multiplier.
  double previous_frame_distance_factor = 2.0;
  // A label not seen for this many frames retires (is never given again).
  int retire_after_frames = 10;
  absl::Status Validate() const;
};


// Distance from a point to a polyline (open), and the index of the nearest vertex.
double DistanceToPolyline(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line,
                          int* nearest_vertex = nullptr);

// The longest segment of a polyline, px (0 for fewer than two points).
double LongestSegment(const std::vector<Eigen::Vector2d>& line);

// DistanceToPolyline where that is at most max_distance_px (the same value and nearest vertex,
// bit for bit); otherwise some value above max_distance_px. For many points against one line:
// `longest` is LongestSegment(line), computed once, and the search skips the parts of the line
// that cannot come within the bound.
double DistanceToPolylineWithin(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line,
                                double longest, double max_distance_px,
                                int* nearest_vertex = nullptr);

// Match cost of a displaced reference contour against a target contour: mean distance over the
// overlapping points; overlap = fraction of the shorter contour covered. Returns false when they
// do not overlap enough.
bool ContourMatchCost(const std::vector<Eigen::Vector2d>& warped_reference,
                      const std::vector<Eigen::Vector2d>& target, double overlap_distance_px,
                      double* mean_distance_px, double* overlap_fraction);

// One-to-one matching of reference contours (warped by the flow) to target contours. Returns, per
// target contour, the index of its reference contour or -1.
std::vector<int> MatchContours(const std::vector<std::vector<Eigen::Vector2d>>& reference,
                               const std::vector<std::vector<Eigen::Vector2d>>& target,
                               const FlowField& flow, double max_mean_distance_px,
                               const RegistryOptions& options);

// The session's registry. Not thread-safe (one per session).
class LabelRegistry {
 public:
  explicit LabelRegistry(RegistryOptions options = {}) : options_(options) {}

  // Makes these contours the reference: contours with label -1 get new labels; others keep
  // theirs (a reference switch). Returns the labels in order.
  std::vector<int> SetReference(int64_t frame_index, std::vector<LabelledContour2d> contours);

  // Labels for a target frame's contours given the reference->target flow (empty flow: only the
  // previous-frame matching). image_min_side_px scales the distance threshold.
  std::vector<int> Assign(int64_t frame_index, const std::vector<std::vector<Eigen::Vector2d>>& target,
                          const FlowField& reference_to_target_flow, int image_min_side_px);

  const std::vector<LabelledContour2d>& reference() const { return reference_; }
  int64_t reference_index() const { return reference_index_; }
  // Labels alive (seen within retire_after_frames).
  std::vector<int> ActiveLabels(int64_t frame_index) const;
  int next_label() const { return next_label_; }

 private:
  int NewLabel(int64_t frame_index);
  RegistryOptions options_;
  std::vector<LabelledContour2d> reference_;
  int64_t reference_index_ = -1;
  std::vector<LabelledContour2d> previous_;
  int next_label_ = 0;
  std::map<int, int64_t> last_seen_;
};

}  // namespace haustra
