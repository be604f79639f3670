// The registered model's rings (Xu et al., Eq. 13 read as fusion): every observation of one
// fold label, mapped into the world frame with its frame's pose, is binned by azimuth around
// the lumen axis and combined per bin by a median, so that single-frame depth errors average
// out; the ring is then laid on its plane across the lumen and smoothed. The model keeps the
// rings whose observations agree (the fusion residual) and that run around the lumen (the
// radial spread), one ring per fold (the doubled-ring test).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "core/common/geometry.h"
#include "core/pipeline/types.h"

namespace haustra {

// One frame's view of a fold, in the world frame.
struct FoldObservation {
  int64_t frame_index = 0;
  Points3d points_world_mm;
  Eigen::Vector3d lumen_axis_world = Eigen::Vector3d::UnitZ();  // unit direction
  Eigen::Vector3d camera_centre_world = Eigen::Vector3d::Zero();
  bool closed = false;
};

struct FusionOptions {
  // Azimuth bins around the lumen axis, >= 8 (per bin and observation: the mean of its points;
  // across observations: the component-wise median).
  int azimuth_bins = 90;
  // A fused ring is closed when at least this fraction of the bins is covered and some
  // observation was closed; (0, 1].
  double closed_coverage = 0.9;
  // Bins seen by fewer observations than this fraction of the fold's observations (at least 1)
  // are left out; [0, 1].
  double min_bin_observation_fraction = 0.25;
  // The fused points' distance from the axis and height along it are averaged over this many
  // neighbouring covered bins on each side (wrapping around a closed ring), >= 0.
  int smoothing_half_bins = 2;
  // Planar rings: the fused points are moved along their rays (from the observing cameras'
  // mean centre) onto the plane across the lumen axis through their median height. The rays
  // keep where the ridge is seen; the plane takes the ring's median distance (the brightness
  // depth errs around a ring with the wall's slant and the light).
  bool planar_rings = true;
  // The model keeps a fold seen in at least max(min_observations, min_observation_fraction x
  // min(the session's registered frames, observation_window_frames)) frames (>= 1; [0, 1];
  // frames, >= 1): a fold that flickers is dropped, and a fold passed long ago stays however
  // long the session grows (a 2,000-frame session asked 400 observations of each fold without
  // the window, and its model emptied). 50 frames: 10-25 s at 2-6 frames/s.
  int min_observations = 3;
  double min_observation_fraction = 0.2;
  int observation_window_frames = 50;
  // The model keeps a ring that covers at least this fraction of the azimuth bins; [0, 1].
  double min_coverage = 0.5;
  // The model keeps a ring only when the median distance of its observations' points to the
  // fused ring (as observed, before the planar step), measured across each point's viewing ray,
  // is at most this fraction of the ring's mean radius about the lumen axis, > 0: a ridge is
  // fixed in the world, an edge of shading moves with the light; along the ray lies the
  // brightness depth's error, which the fusion's median absorbs. Folds: phantom 0.02-0.05,
  // path-traced 0.02-0.10 (their distance in 3D: 0.05-0.42, the far and the back-and-forth
  // passes' highest).
  double max_fusion_residual = 0.15;
  // ... and when the standard deviation of the fused points' distances to the lumen axis (for
  // a closed ring: about their fit by the azimuth's harmonics up to the third, the haustral
  // lobes) is at most this fraction of their mean, > 0. Closed rings: phantom folds 0.005-0.07,
  // three-lobed path-traced folds 0.03-0.14 (their plain spread 0.22-0.29); open arcs, plain
  // spread: phantom folds 0.06-0.09, a doubled edge 0.3-0.36.
  double max_radial_spread = 0.25;
  // Two kept rings whose points lie, in the median, within this fraction of a ring's mean
  // radius of it are one fold seen twice; the weaker is dropped (folds stand over half a lumen
  // radius apart). >= 0; 0 keeps every ring.
  double max_duplicate_distance_fraction = 0.4;
  // FoldMap (a session's folds): observations kept per label for its fusion, >= 8; beyond,
  // every second one is dropped and from then on every second one is kept (the stride doubles
  // each time), so the sample spans the fold's whole life evenly (a fold seen for 10,000 frames
  // fuses at most this many; its last views, as it is lost, weigh no more than the others).
  int max_kept_observations = 64;
  // FoldMap: a label not observed for this many registered frames is retired, >= 1: fused once
  // with the model's tests, its ring kept (merged into a kept ring it doubles, or into the
  // ring of a label lost at most this many frames before it began whose last views it doubles:
  // one fold, one label) and its observations freed. 50 frames: 10-25 s at 2-6 frames/s.
  int retire_after_frames = 50;
  // FoldMap: a live label is tested, each time it has this many more observations (>= 1), for
  // a retired ring that is its fold seen again (a fold passed forward and seen again on the way
  // back): a ring retired before the label was first seen that doubles the label's ring
  // (max_duplicate_distance_fraction) as it is, or moved by the drift between the two
  // sightings of the last fold found again this way. The label then reports into that ring
  // (its first frame and label, the counts of both, and the geometry of the stronger of the
  // two; the label's, when found across the drift, moved onto the retired ring's centroid)
  // instead of a ring of its own. A label that has found its ring is tested again as its own
  // ring grows, and moves to a nearer ring that it doubles (its first observations can double
  // a neighbouring fold); it keeps its ring when it doubles none.
  int revisit_check_observations = 8;
  absl::Status Validate() const;
};

// Fuses the observations of one label into a registered fold (points ordered by azimuth).
// as_observed (optional): the same ring without the planar step (FusionOptions::planar_rings),
// from the same binning.
RegisteredFold FuseFold(int label, const std::vector<FoldObservation>& observations,
                        const FusionOptions& options, RegisteredFold* as_observed = nullptr);

// Shape of a fused ring about the lumen axis (the line through the ring's centroid along the
// observations' mean lumen direction): the relative spread of the ring's distances to that axis
// (std / mean) and the median distance of the observations' points to the ring, relative to
// the ring's mean radius (the residual after fusion).
struct RingShape {
  double radial_spread = 0.0;
  double residual = 0.0;
};
RingShape MeasureRing(const RegisteredFold& fold, const std::vector<FoldObservation>& observations);

// A ring's centroid, largest and mean distance from it: the doubled-ring test's cheap bound.
struct RingSphere {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double max_radius = 0.0;
  double mean_radius = 0.0;
  static RingSphere Of(const Points3d& ring);
};
// Whether ring a doubles ring b: the median distance of a's points to b's nearest is below
// max_fraction of b's mean radius (0: never). Rings whose spheres are too far apart for it are
// skipped without the point-to-point search.
bool Doubles(const Points3d& a, const RingSphere& sphere_a, const Points3d& b,
             const RingSphere& sphere_b, double max_fraction);

// The doubled-ring test's order: a before b when a is closed and b open, then when a fuses more
// observations, then when its fusion residual is the lesser.
bool StrongerRing(const RegisteredFold& a, double residual_a, const RegisteredFold& b,
                  double residual_b);

// The doubled-ring test of the model (FusionOptions::max_duplicate_distance_fraction): strongest
// first (StrongerRing, with residuals[i] the fusion residual of folds[i]), a ring
// whose points lie, in the median, within max_distance_fraction of a kept ring's mean radius
// of that ring is dropped. 0 keeps every ring. Returns the kept rings ordered by label.
// The first `settled` rings are known not to double one another (FoldMap's retired rings, tested
// when each retired), and are not tested against each other again.
std::vector<RegisteredFold> DropDoubledRings(std::vector<RegisteredFold> folds,
                                             const std::vector<double>& residuals,
                                             double max_distance_fraction, size_t settled = 0);

// A model ring's confidence, [0, 1]: (1 - residual / max_fusion_residual), clamped, times
// 1 - exp(-observations / 10).
double RingConfidence(double residual, int observations, const FusionOptions& options);

// The session's model rings: each label's observations fused (FuseFold), kept when seen often
// enough (FusionOptions::min_observations; of registered_frames registered frames) and when its shape passes the residual and
// spread tests, then one ring per fold (DropDoubledRings).
std::vector<RegisteredFold> FuseModelRings(const std::map<int, std::vector<FoldObservation>>& observations,
                                           size_t registered_frames, const FusionOptions& options);

// A session's folds, in memory that grows with the colon seen, not with the frames: each live
// label keeps a bounded sample of its observations (FusionOptions::max_kept_observations) and
// the counts over all of them; a label not seen for retire_after_frames is fused once and kept
// as its ring alone (merged into a retired ring it doubles, by geometry). A live label that is
// a retired ring's fold seen again (FusionOptions::revisit_check_observations) reports into
// that ring. Without revisits, Rings() gives what FuseModelRings would give on every
// observation, up to the thinning.
class FoldMap {
 public:
  explicit FoldMap(FusionOptions options) : options_(std::move(options)) {}
  // Adds a frame's observation of a label; frames in order.
  void Add(int label, FoldObservation observation);
  // After each registered frame (registered_frames so far, this one included): retires the
  // labels not observed for more than retire_after_frames of them.
  void EndFrame(size_t registered_frames);
  // The model's rings: the retired rings and the live labels' fusions, one ring per fold.
  std::vector<RegisteredFold> Rings(size_t registered_frames) const;

  size_t live_labels() const { return live_.size(); }
  size_t retired_rings() const { return retired_.size(); }
  // Live labels found to be a retired ring's fold seen again.
  size_t revisits() const { return revisits_.size(); }
  // The drift between the two sightings of the last fold found again (its retired ring's
  // centroid minus its live ring's, world mm); zero before any.
  const Eigen::Vector3d& revisit_offset_mm() const { return revisit_offset_mm_; }
  // Observations held for fusion, over every live label.
  size_t kept_observations() const;

 private:
  struct History {
    std::vector<FoldObservation> kept;  // by frame index
    int64_t first_frame = 0;
    int64_t last_frame = 0;
    int observations = 0;  // all of them, kept or thinned
    int stride = 1;        // every stride-th observation is kept
    std::vector<FoldObservation> last;  // the last revisit_check_observations, in order
    size_t last_registered = 0;  // registered frames before its last observation's frame
    int revisit_tested_at = 0;   // observations when last tested for a revisit
  };
  struct Ring {
    RegisteredFold fold;
    double residual = 0.0;
    RingSphere sphere;  // of fold.points_world_mm
    // The fusion of its last label's last views, where the label was lost (empty when those
    // fail the model's tests): a label that begins soon after is tested against it too.
    Points3d end_points_world_mm;
    RingSphere end_sphere;
  };
  // The ring of the label's last views (FusionOptions::revisit_check_observations of them).
  void SetEnd(int label, const History& history, Ring* ring) const;

  // The label's ring when it passes the model's tests.
  std::optional<Ring> Fuse(int label, const History& history, size_t registered_frames) const;
  // Keeps a retired label's ring, merged into a retired ring that it doubles or that doubles it
  // (either way round: DropDoubledRings tests the weaker against the stronger), so that no two
  // retired rings double each other; or into a retired ring whose last label was lost at most
  // retire_after_frames before this one began, when it doubles that label's last views (the
  // fold found again: over a fold's life the trajectory drifts, and its ring from its whole
  // life can lie beyond the doubling distance from where it was lost).
  void Retire(Ring ring);
  // Links the live label to the retired ring that is its fold seen again, if there is one.
  void FindRevisit(int label, const History& history, size_t registered_frames);

  FusionOptions options_;
  size_t registered_ = 0;
  std::map<int, History> live_;
  // Each live label's fusion of its kept observations (none when the ring fails the model's
  // tests), kept until the label is observed again or retires: Rings() runs for every GetModel,
  // and a label out of view is fused once, not at every call. Rings() is const and fills it, so
  // a FoldMap is used from one thread at a time (as a session's reconstructor is).
  mutable std::map<int, std::optional<Ring>> fused_;
  std::vector<Ring> retired_;
  // A live label that is a retired ring's fold seen again: the ring's index in retired_, and
  // the drift that carries the label's ring onto it: zero when it was found where it is, else
  // the difference of their centroids.
  struct Revisit {
    size_t ring = 0;
    Eigen::Vector3d drift_mm = Eigen::Vector3d::Zero();
  };
  // The retired ring of a revisit with the live label's counts, and its geometry when the live
  // ring is the stronger (StrongerRing), moved by the drift.
  Ring Joined(const Ring& retired, int label, const History& history, const Revisit& revisit,
              size_t registered_frames) const;
  std::map<int, Revisit> revisits_;
  Eigen::Vector3d revisit_offset_mm_ = Eigen::Vector3d::Zero();
};

}  // namespace haustra
