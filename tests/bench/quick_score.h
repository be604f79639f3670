// A small, self-contained scorer used while core/eval is not available to a tool: the fold depth,
// circumference and ref_from_last motion errors of ../shared/docs/evaluation.md (reference =
// first trajectory frame, ray-angle matching within 4 degrees, scale from the nearest matched
// fold unless metric). core/eval is the authority; this exists for quick tuning loops.
#pragma once

#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"
#include "core/common/camera.h"
#include "core/common/geometry.h"
#include "core/pipeline/reconstructor.h"

namespace haustra::quick {

struct GtRing {
  Points3d points_world;
  bool closed = true;
};

struct Score {
  int visible = 0, matched = 0, scored = 0;
  double depth_err_pct = 0, circ_err_pct = 0;
  double trans_err_pct = NAN, rot_err_pct = NAN;
  double trans_err_mm = NAN, rot_err_deg = NAN;
  int frames_with_pose = 0;
  std::string detail;
};

inline Eigen::Vector3d MeanRay(const Points3d& pts) {
  Eigen::Vector3d m = Eigen::Vector3d::Zero();
  for (const auto& p : pts) m += p.normalized();
  return m.normalized();
}

// Mean angle between two rings' rays at equal azimuths around the GT ring's mean ray.
inline std::optional<double> RingAngleDeg(const Points3d& gt, const Points3d& rec, int bins = 72) {
  const Eigen::Vector3d m = MeanRay(gt);
  const Eigen::Vector3d h = std::abs(m.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  const Eigen::Vector3d e1 = m.cross(h).normalized(), e2 = m.cross(e1);
  auto binned = [&](const Points3d& pts) {
    std::vector<Eigen::Vector3d> sum(bins, Eigen::Vector3d::Zero());
    for (const auto& p : pts) {
      const Eigen::Vector3d r = p.normalized();
      double az = std::atan2(r.dot(e2), r.dot(e1));
      if (az < 0) az += 2 * M_PI;
      sum[std::min(bins - 1, static_cast<int>(az / (2 * M_PI) * bins))] += r;
    }
    return sum;
  };
  const auto a = binned(gt), b = binned(rec);
  double total = 0;
  int n = 0;
  for (int i = 0; i < bins; ++i) {
    if (a[i].norm() < 1e-9 || b[i].norm() < 1e-9) continue;
    total += std::acos(std::clamp(a[i].normalized().dot(b[i].normalized()), -1.0, 1.0));
    ++n;
  }
  if (n < 8) return std::nullopt;
  return total / n * 180.0 / M_PI;
}

inline Score ScoreModel(const ReconstructionModel& model, const Camera& camera,
                        const std::vector<Eigen::Isometry3d>& gt_world_from_cam,
                        const std::vector<int64_t>& frame_index_of_pose_unused,
                        const std::vector<GtRing>& gt_rings) {
  Score s;
  s.frames_with_pose = static_cast<int>(model.trajectory.size());
  if (model.trajectory.empty()) return s;
  const int64_t ref = model.trajectory.front().index;
  const Eigen::Isometry3d cam_from_world = gt_world_from_cam[ref].inverse();
  struct Row { double depth_gt, depth_rec, circ_gt, circ_rec; bool circ; };
  std::vector<Row> rows;
  // Visible GT rings in the reference camera.
  std::vector<Points3d> gcs;
  for (const auto& g : gt_rings) {
    const Points3d gc = Transform(cam_from_world, g.points_world);
    int seen = 0;
    for (const auto& p : gc) seen += (p.z() > 0 && camera.Sees(p)) ? 1 : 0;
    if (seen < 0.8 * gc.size()) continue;
    gcs.push_back(gc);
  }
  s.visible = static_cast<int>(gcs.size());
  // Each reconstructed ring picks its nearest GT ring within 4 deg; a GT ring keeps the nearest.
  std::vector<int> rec_of(gcs.size(), -1);
  std::vector<double> angle_of(gcs.size(), 1e9);
  for (size_t k = 0; k < model.folds.size(); ++k) {
    const auto& f = model.folds[k];
    if (f.points_world_mm.size() < 8) continue;
    int best = -1;
    double best_angle = 4.0;
    for (size_t g = 0; g < gcs.size(); ++g) {
      const auto a = RingAngleDeg(gcs[g], f.points_world_mm);
      if (a && *a < best_angle) { best_angle = *a; best = static_cast<int>(g); }
    }
    if (best >= 0 && best_angle < angle_of[best]) { angle_of[best] = best_angle; rec_of[best] = static_cast<int>(k); }
  }
  for (size_t g = 0; g < gcs.size(); ++g) {
    const Points3d& gc = gcs[g];
    if (rec_of[g] < 0) { rows.push_back({ArcLengthCentroid(gc, true).z(), NAN, 0, 0, false}); continue; }
    ++s.matched;
    const auto& f = model.folds[rec_of[g]];
    rows.push_back({ArcLengthCentroid(gc, true).z(), ArcLengthCentroid(f.points_world_mm, f.closed).z(),
                    PolylineLength(gc, true), PolylineLength(f.points_world_mm, true), f.closed});
  }
  // Scale from the nearest matched fold.
  double scale = 1.0;
  int scale_row = -1;
  if (!model.metric_scale) {
    for (size_t i = 0; i < rows.size(); ++i) {
      if (std::isnan(rows[i].depth_rec)) continue;
      if (scale_row < 0 || rows[i].depth_gt < rows[scale_row].depth_gt) scale_row = static_cast<int>(i);
    }
    if (scale_row >= 0) scale = rows[scale_row].depth_gt / rows[scale_row].depth_rec;
  }
  int nd = 0, nc = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    if (static_cast<int>(i) == scale_row || std::isnan(rows[i].depth_rec)) continue;
    const auto& r = rows[i];
    const double de = 100 * std::abs(scale * r.depth_rec - r.depth_gt) / r.depth_gt;
    s.depth_err_pct += de;
    ++nd;
    s.detail += absl::StrFormat(" d%.0f/%.0f", r.depth_gt, scale * r.depth_rec);
    if (r.circ) {
      s.circ_err_pct += 100 * std::abs(scale * r.circ_rec - r.circ_gt) / r.circ_gt;
      s.detail += absl::StrFormat(" c%.0f/%.0f", r.circ_gt, scale * r.circ_rec);
      ++nc;
    }
  }
  s.scored = nd;
  if (nd) s.depth_err_pct /= nd; else s.depth_err_pct = NAN;
  if (nc) s.circ_err_pct /= nc; else s.circ_err_pct = NAN;
  // Motion: ref_from_last.
  if (model.trajectory.size() >= 2) {
    const auto& last = model.trajectory.back();
    const Eigen::Isometry3d gt = cam_from_world * gt_world_from_cam[last.index];
    const Eigen::Isometry3d est = last.world_from_frame;  // world = reference camera
    const Eigen::Vector3d t = scale * est.translation();
    s.trans_err_mm = (t - gt.translation()).norm();
    s.trans_err_pct = 100 * s.trans_err_mm / gt.translation().norm();
    const Eigen::Vector3d rg = RotationVector(gt.linear()), re = RotationVector(est.linear());
    s.rot_err_deg = (rg - re).norm() * 180 / M_PI;
    s.rot_err_pct = 100 * (rg - re).norm() / rg.norm();
    s.detail += absl::StrFormat(" t_gt=(%.2f %.2f %.2f) t=(%.2f %.2f %.2f) r_gt=(%.2f %.2f %.2f) r=(%.2f %.2f %.2f)",
                                gt.translation().x(), gt.translation().y(), gt.translation().z(), t.x(), t.y(), t.z(),
                                rg.x() * 57.3, rg.y() * 57.3, rg.z() * 57.3, re.x() * 57.3, re.y() * 57.3, re.z() * 57.3);
  }
  return s;
}

}  // namespace haustra::quick
