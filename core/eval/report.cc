#include "core/eval/report.h"

#include <string>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"

namespace haustra::eval {
namespace {

nlohmann::json Vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

nlohmann::json AteJson(const std::optional<AteResult>& a) {
  if (!a) return nullptr;
  return {{"n", a->n}, {"rmse_mm", a->rmse_mm}, {"scale", a->scale}};
}

nlohmann::json OptJson(const std::optional<double>& v) {
  return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
}

std::string Pct(const std::optional<double>& v) {
  return v ? absl::StrFormat("%.1f %%", *v) : std::string("n/a");
}

// The sequence and its frame counts.
std::string HeaderLines(const EvalReport& r) {
  std::string out;
  absl::StrAppend(&out, "Sequence ", r.sequence, ": ", r.trajectory.frames_reconstructed, " / ",
                  r.trajectory.frames, " frames reconstructed");
  if (r.trajectory.unmatched_lines > 0) {
    absl::StrAppend(&out, " (", r.trajectory.unmatched_lines,
                    " trajectory lines match no frame timestamp)");
  }
  absl::StrAppend(&out, "\n\n");

  return out;
}

// One row of Table I/III.
std::string FoldRowLine(const FoldRow& row) {
  std::string out;
  const std::string rec_id = row.rec_id ? absl::StrCat(*row.rec_id) : "-";
  std::string note;
  if (row.scale_reference)
    note = "0#: scale reference";
  else if (!row.rec_id && row.visible)
    note = "NOT FOUND (failure)";
  else if (!row.rec_id)
    note = "not visible";
  else if (!row.visible)
    note = "matched, not visible";
  if (row.rec_id)
    absl::StrAppend(&note, note.empty() ? "" : "; ",
                    absl::StrFormat("angle %.2f deg", row.match_angle_deg));
  if (row.image_separation_px)
    absl::StrAppend(&note, note.empty() ? "" : "; ",
                    absl::StrFormat("%.1f px from another GT ring", *row.image_separation_px));
  if (!row.rec_id) {
    absl::StrAppend(
        &out, absl::StrFormat("  %-6d %-5s %-5s | %9.2f %9s %8s %7s | %9.2f %9s %8s %7s | %s\n",
                              row.gt_id, rec_id, row.visible ? "yes" : "no", row.depth_gt_mm, "-",
                              "-", "-", row.circumference_gt_mm, "-", "-", "-", note));
    return out;
  }
  const std::string circ_rec =
      row.circumference_scored ? absl::StrFormat("%9.2f", row.circumference_rec_mm) : "open";
  const std::string circ_diff =
      row.circumference_scored ? absl::StrFormat("%8.2f", row.circumference_abs_diff_mm) : "-";
  const std::string circ_pct =
      row.circumference_scored ? absl::StrFormat("%7.1f", row.circumference_error_pct) : "-";
  absl::StrAppend(
      &out, absl::StrFormat("  %-6d %-5s %-5s | %9.2f %9.2f %8.2f %7.1f | %9.2f %9s %8s %7s | %s\n",
                            row.gt_id, rec_id, row.visible ? "yes" : "no", row.depth_gt_mm,
                            row.depth_rec_mm, row.depth_abs_diff_mm, row.depth_error_pct,
                            row.circumference_gt_mm, circ_rec, circ_diff, circ_pct, note));
  return out;
}

// Table I / III: folds.
std::string FoldTable(const EvalReport& r) {
  std::string out;
  const FoldMetrics& f = r.folds;
  absl::StrAppend(&out, "Table I/III. Fold depth and circumference (reference camera = frame ",
                  r.trajectory.ref_index, ")\n");
  if (!f.available) {
    absl::StrAppend(&out,
                    "  not available (the sequence has no gt/folds.json or gt/poses.txt)\n\n");
  } else {
    absl::StrAppend(&out,
                    absl::StrFormat("  scale s = %.6g, source: %s\n", f.scale, f.scale_source));
    absl::StrAppend(
        &out,
        absl::StrFormat("  GT folds %d, visible %d, matched %d (%d of them visible), not found %d, "
                        "reconstructed rings %d (%d unmatched)\n",
                        f.gt_folds, f.visible, f.matched, f.matched_visible, f.failures,
                        f.rec_rings, f.rec_unmatched));
    absl::StrAppend(
        &out, absl::StrFormat("  %-6s %-5s %-5s | %9s %9s %8s %7s | %9s %9s %8s %7s | %s\n", "fold",
                              "rec", "vis", "depth GT", "depth rec", "|diff|", "err %", "circ GT",
                              "circ rec", "|diff|", "err %", "note"));
    for (const FoldRow& row : f.rows) absl::StrAppend(&out, FoldRowLine(row));
    absl::StrAppend(
        &out,
        absl::StrFormat(
            "  depth: MAD %.2f mm, mean error %.1f %% over %d folds; circumference: MAD %.2f mm, "
            "mean error %.1f %% over %d folds\n\n",
            f.depth_mad_mm, f.depth_error_pct_mean, f.scored_depth, f.circumference_mad_mm,
            f.circumference_error_pct_mean, f.scored_circumference));
  }

  return out;
}

// Table II: motion ref_from_last.
std::string MotionTable(const EvalReport& r) {
  std::string out;
  const MotionMetrics& m = r.motion;
  absl::StrAppend(&out, "Table II. Motion ref_from_last");
  if (!m.available) {
    absl::StrAppend(&out, ": not available (no GT poses, or a single reconstructed frame)\n\n");
  } else {
    absl::StrAppend(&out, absl::StrFormat(" (frame %d from frame %d), scale s = %.6g (%s)\n",
                                          m.last_index, m.ref_index, m.scale, m.scale_source));
    absl::StrAppend(&out,
                    absl::StrFormat("  %-12s %9s %9s %9s | %9s\n", "", "x", "y", "z", "norm"));
    absl::StrAppend(
        &out, absl::StrFormat("  %-12s %9.3f %9.3f %9.3f | %9.3f\n", "t GT (mm)", m.t_gt_mm.x(),
                              m.t_gt_mm.y(), m.t_gt_mm.z(), m.translation_gt_mm));
    absl::StrAppend(
        &out, absl::StrFormat("  %-12s %9.3f %9.3f %9.3f | %9.3f\n", "t est (mm)", m.t_est_mm.x(),
                              m.t_est_mm.y(), m.t_est_mm.z(), m.t_est_mm.norm()));
    absl::StrAppend(
        &out, absl::StrFormat("  %-12s %9.3f %9.3f %9.3f | %9.3f\n", "r GT (deg)", m.r_gt_deg.x(),
                              m.r_gt_deg.y(), m.r_gt_deg.z(), m.rotation_gt_deg));
    absl::StrAppend(
        &out, absl::StrFormat("  %-12s %9.3f %9.3f %9.3f | %9.3f\n", "r est (deg)", m.r_est_deg.x(),
                              m.r_est_deg.y(), m.r_est_deg.z(), m.r_est_deg.norm()));
    absl::StrAppend(
        &out,
        absl::StrFormat(
            "  translation error %.3f mm (%s), rotation error %.3f deg (%s; geodesic %.3f deg)\n\n",
            m.translation_error_mm, Pct(m.translation_error_pct), m.rotation_error_deg,
            Pct(m.rotation_error_pct), m.rotation_geodesic_error_deg));
  }

  return out;
}

// ATE, RPE and travel distance.
std::string TrajectorySection(const EvalReport& r) {
  std::string out;
  const TrajectoryMetrics& t = r.trajectory;
  absl::StrAppend(&out, "Trajectory\n");
  if (!t.has_gt) {
    absl::StrAppend(&out, "  not available (no gt/poses.txt)\n\n");
  } else {
    if (t.ate_sim3) {
      absl::StrAppend(&out, absl::StrFormat("  ATE (Sim(3) Umeyama, %d frames): RMSE %.3f mm, "
                                            "alignment scale %.6g\n",
                                            t.ate_sim3->n, t.ate_sim3->rmse_mm, t.ate_sim3->scale));
    } else {
      absl::StrAppend(&out, "  ATE: not available (fewer than 3 frames)\n");
    }
    if (t.ate_se3) {
      absl::StrAppend(&out, absl::StrFormat("  ATE (SE(3), metric reconstruction): RMSE %.3f mm\n",
                                            t.ate_se3->rmse_mm));
    }
    if (t.ate_se3_scaled) {
      absl::StrAppend(&out, absl::StrFormat("  ATE (SE(3) after the fold 0# scale): RMSE %.3f mm\n",
                                            t.ate_se3_scaled->rmse_mm));
    }
    absl::StrAppend(
        &out, absl::StrFormat(
                  "  RPE (gap %d frames, %d pairs, scale %.6g from %s): translation RMSE %.3f mm, "
                  "rotation RMSE %.3f deg\n",
                  t.rpe_gap_frames, t.rpe_pairs, t.rpe_scale, t.rpe_scale_source,
                  t.rpe_translation_rmse_mm, t.rpe_rotation_rmse_deg));
    if (t.travel_available) {
      absl::StrAppend(
          &out, absl::StrFormat(
                    "  Travel distance (scale %.6g from %s): true %.2f mm, estimated %.2f mm, "
                    "error %.2f mm (%.1f %%)\n",
                    t.travel_scale, t.travel_scale_source, t.travel_gt_mm, t.travel_est_mm,
                    t.travel_error_mm, t.travel_error_pct));
    }
    if (t.end_point_error_mm) {
      absl::StrAppend(&out, absl::StrFormat("  End point (frame %d): error %.2f mm (%s of the true "
                                            "path)\n",
                                            t.last_index, *t.end_point_error_mm,
                                            Pct(t.end_point_error_pct)));
    }
    if (t.reported_travel_mm) {
      absl::StrAppend(&out, absl::StrFormat("  Reported at frame %d (scale %g): travel %.2f mm (%s off the true path), "
                                            "from the start %.2f mm (true %.2f mm; %s of the path off)\n",
                                            t.last_index, t.travel_scale, *t.reported_travel_mm,
                                            Pct(t.reported_travel_error_pct), *t.reported_from_start_mm,
                                            *t.from_start_gt_mm, Pct(t.reported_from_start_error_pct)));
    }
    absl::StrAppend(&out, "\n");
  }

  return out;
}

// Dense depth.
std::string DenseDepthSection(const EvalReport& r) {
  std::string out;
  const DepthMetrics& d = r.depth;
  absl::StrAppend(&out, "Dense depth (per-frame median scaling");
  if (d.cap_mm > 0) absl::StrAppend(&out, absl::StrFormat(", cap %.0f mm", d.cap_mm));
  absl::StrAppend(&out, ")\n");
  if (!d.available) {
    absl::StrAppend(&out, absl::StrFormat("  not available (%d estimates, no GT depth to score)\n",
                                          d.estimates));
  } else {
    absl::StrAppend(
        &out,
        absl::StrFormat(
            "  %d frames: AbsRel %.4f, RMSE %.3f mm, delta<1.25 %.4f (%d estimates unscored)\n",
            d.frames_scored, d.abs_rel, d.rmse_mm, d.delta_1_25, d.estimates_unscored));
  }
  return out;
}

// "found / of   pct" for one line of the front-end table.
std::string CountLine(const std::string& what, int count, int of, const std::optional<double>& pct,
                      const std::string& note) {
  return absl::StrFormat("  %-15s %5d / %-5d %9s  %s\n", what, count, of, Pct(pct), note);
}

std::string OptMs(const std::optional<double>& v, const char* format) {
  return v ? absl::StrFormat(format, *v) : std::string("n/a");
}

// Front end and coverage.
std::string FrontEndSection(const EvalReport& r) {
  const FrontEndMetrics& f = r.front_end;
  std::string out = "\nFront end and coverage\n";
  if (!f.available) {
    absl::StrAppend(&out, "  lumen, posed, frame time: not available (no per-frame records)\n");
  } else {
    absl::StrAppend(&out, CountLine("lumen found", f.lumen_found, f.frames, f.lumen_found_pct,
                                    "of the frames"));
    if (f.lumen_truth_available) {
      absl::StrAppend(
          &out, CountLine("lumen right", f.lumen_right, f.lumen_truth_frames, f.lumen_right_pct,
                          absl::StrFormat("within %.1f px of gt/lumen.csv (frames in view); "
                                          "centre error median %s, p90 %s over %d found",
                                          f.lumen_right_radius_px,
                                          OptMs(f.lumen_centre_error_median_px, "%.1f px"),
                                          OptMs(f.lumen_centre_error_p90_px, "%.1f px"),
                                          f.lumen_centre_scored)));
    } else {
      absl::StrAppend(&out, "  lumen right     n/a (no gt/lumen.csv)\n");
    }
    absl::StrAppend(&out, CountLine("posed", f.posed, f.frames, f.posed_pct, "has_pose"));
  }
  if (r.folds.available) {
    absl::StrAppend(&out, CountLine("fold recall", f.fold_recall_matched, f.fold_recall_gt,
                                    f.fold_recall_pct,
                                    absl::StrFormat("visible GT folds at depth <= %.0f mm",
                                                    f.recall_max_depth_mm)));
    absl::StrAppend(&out, CountLine("fold precision", f.fold_precision_matched,
                                    f.fold_precision_rings, f.fold_precision_pct,
                                    absl::StrFormat("reconstructed rings of >= %d points",
                                                    r.options.min_ring_points)));
  } else {
    absl::StrAppend(&out, "  fold recall, precision: n/a (no gt/folds.json or gt/poses.txt)\n");
  }
  if (r.trajectory.end_point_error_mm) {
    absl::StrAppend(&out, absl::StrFormat("  %-15s %s of the true path (%.2f mm; ATE above)\n",
                                          "end point", Pct(r.trajectory.end_point_error_pct),
                                          *r.trajectory.end_point_error_mm));
  }
  if (f.available) {
    absl::StrAppend(&out, absl::StrFormat("  %-15s median %s, slowest %s over %d frames (the "
                                          "pipeline's total, decode excluded)\n",
                                          "frame time", OptMs(f.frame_time_median_ms, "%.2f ms"),
                                          OptMs(f.frame_time_max_ms, "%.2f ms"), f.frames_timed));
  }
  return out;
}

std::string Rho(const std::optional<double>& rho) {
  return rho ? absl::StrFormat("%+.2f", *rho) : std::string("n/a");
}

// Pose confidence against the poses' errors.
std::string PoseConfidenceSection(const EvalReport& r) {
  const PoseConfidenceMetrics& p = r.pose_confidence;
  std::string out = "\nPose confidence (Spearman rho against the error of ref_from_frame; -1 = ranks them exactly)\n";
  if (!p.available) {
    absl::StrAppend(&out, "  not available (no gt/poses.txt or no per-frame records)\n");
    return out;
  }
  absl::StrAppend(&out, absl::StrFormat("  rotation   rho %s over %d frames; median confidence %s; median error %s "
                                        "(confident half), %s (the rest)\n",
                                        Rho(p.rho_rotation), p.frames_scored,
                                        OptMs(p.confidence_median, "%.3f"),
                                        OptMs(p.rotation_error_median_confident_deg, "%.3f deg"),
                                        OptMs(p.rotation_error_median_doubtful_deg, "%.3f deg")));
  absl::StrAppend(&out, absl::StrFormat("  direction  rho %s over %d frames (true translation >= %.1f mm)\n",
                                        Rho(p.rho_direction), p.direction_scored,
                                        r.options.min_translation_for_pct_mm));
  return out;
}

// The motion's scale per reference and its drift at each switch.
std::string ReferenceScaleSection(const EvalReport& r) {
  const ReferenceScaleMetrics& rs = r.reference_scale;
  std::string out = "\nScale per reference (least-squares scale of each reference's ref_from_frame translations)\n";
  if (!rs.available) {
    absl::StrAppend(&out, "  not available (no gt/poses.txt or no per-frame records)\n");
    return out;
  }
  absl::StrAppend(&out, absl::StrFormat("  %d references scored, %d switches: drift per switch median %s, max %s; "
                                        "last / first scale %s\n",
                                        static_cast<int>(rs.segments.size()), rs.switches_scored,
                                        OptMs(rs.drift_median_pct, "%.1f %%"), OptMs(rs.drift_max_pct, "%.1f %%"),
                                        OptMs(rs.last_to_first_ratio, "%.3f")));
  return out;
}

// The model over the whole pass: every fold the capsule came near, each once.
std::string ModelPassSection(const EvalReport& r) {
  const ModelPassMetrics& mp = r.model_pass;
  std::string out = "\nModel over the pass (each model ring matched in the camera of its first frame)\n";
  if (!mp.available) {
    absl::StrAppend(&out, "  not available (no gt/poses.txt or gt/folds.json)\n");
    return out;
  }
  absl::StrAppend(&out, absl::StrFormat(
      "  GT folds seen within %.0f mm of some posed frame: %d; held once %d, more than once %d, not "
      "held %d\n  model rings %d, matching no GT fold %d (%d without a posed first frame)\n",
      r.options.recall_max_depth_mm, mp.gt_seen, mp.held_once, mp.held_more, mp.not_held, mp.rings,
      mp.rings_unmatched, mp.rings_not_scored));
  std::vector<std::string> doubled, missing, unmatched;
  for (const ModelPassMetrics::Fold& f : mp.seen_folds) {
    if (f.held_by.empty()) missing.push_back(absl::StrCat(f.gt_id));
    if (f.held_by.size() >= 2) {
      doubled.push_back(absl::StrCat(f.gt_id, " (rings ", absl::StrJoin(f.held_by, ", "), ")"));
    }
  }
  for (const ModelPassMetrics::Ring& ring : mp.ring_matches) {
    if (!ring.gt_id) unmatched.push_back(absl::StrCat(ring.label));
  }
  if (!doubled.empty()) absl::StrAppend(&out, "  GT folds held more than once: ", absl::StrJoin(doubled, "; "), "\n");
  if (!missing.empty()) absl::StrAppend(&out, "  GT folds not held: ", absl::StrJoin(missing, ", "), "\n");
  if (!unmatched.empty()) absl::StrAppend(&out, "  model rings matching no GT fold (or not scored): ", absl::StrJoin(unmatched, ", "), "\n");
  return out;
}

nlohmann::json OptionsJson(const EvalOptions& o) {
  return {{"timestamp_tolerance_s", o.timestamp_tolerance_s},
          {"visible_min_fraction", o.visible_min_fraction},
          {"match_max_angle_deg", o.match_max_angle_deg},
          {"min_ring_points", o.min_ring_points},
          {"match_azimuths", o.match_azimuths},
          {"min_paired_azimuths", o.min_paired_azimuths},
          {"centroid_samples", o.centroid_samples},
          {"min_translation_for_pct_mm", o.min_translation_for_pct_mm},
          {"min_rotation_for_pct_deg", o.min_rotation_for_pct_deg},
          {"rpe_gap_frames", o.rpe_gap_frames},
          {"depth_cap_mm", o.depth_cap_mm},
          {"lumen_right_fraction", o.lumen_right_fraction},
          {"recall_max_depth_mm", o.recall_max_depth_mm},
          {"travel_truth_step_mm", o.travel_truth_step_mm}};
}

nlohmann::json TrajectoryJson(const TrajectoryMetrics& t) {
  return {{"frames", t.frames},
          {"frames_reconstructed", t.frames_reconstructed},
          {"unmatched_lines", t.unmatched_lines},
          {"ref_index", t.ref_index},
          {"last_index", t.last_index},
          {"has_gt", t.has_gt},
          {"ate_sim3", AteJson(t.ate_sim3)},
          {"ate_se3", AteJson(t.ate_se3)},
          {"ate_se3_scaled", AteJson(t.ate_se3_scaled)},
          {"rpe_gap_frames", t.rpe_gap_frames},
          {"rpe_pairs", t.rpe_pairs},
          {"rpe_scale", t.rpe_scale},
          {"rpe_scale_source", t.rpe_scale_source},
          {"rpe_translation_rmse_mm", t.rpe_translation_rmse_mm},
          {"rpe_rotation_rmse_deg", t.rpe_rotation_rmse_deg},
          {"travel_available", t.travel_available},
          {"travel_scale", t.travel_scale},
          {"travel_scale_source", t.travel_scale_source},
          {"travel_gt_mm", t.travel_gt_mm},
          {"travel_est_mm", t.travel_est_mm},
          {"travel_error_mm", t.travel_error_mm},
          {"travel_error_pct", t.travel_error_pct},
          {"end_point_error_mm", OptJson(t.end_point_error_mm)},
          {"end_point_error_pct", OptJson(t.end_point_error_pct)},
          {"reported_travel_mm", OptJson(t.reported_travel_mm)},
          {"reported_travel_error_pct", OptJson(t.reported_travel_error_pct)},
          {"reported_from_start_mm", OptJson(t.reported_from_start_mm)},
          {"from_start_gt_mm", OptJson(t.from_start_gt_mm)},
          {"reported_from_start_error_pct", OptJson(t.reported_from_start_error_pct)}};
}

nlohmann::json FoldsJson(const FoldMetrics& f) {
  nlohmann::json rows = nlohmann::json::array();
  for (const FoldRow& row : f.rows) {
    rows.push_back({{"gt_id", row.gt_id},
                    {"rec_id", row.rec_id ? nlohmann::json(*row.rec_id) : nlohmann::json(nullptr)},
                    {"visible", row.visible},
                    {"matchable", row.matchable},
                    {"scale_reference", row.scale_reference},
                    {"scored", row.scored},
                    {"match_angle_deg", row.match_angle_deg},
                    {"image_separation_px", row.image_separation_px ? nlohmann::json(*row.image_separation_px)
                                                                     : nlohmann::json(nullptr)},
                    {"depth_gt_mm", row.depth_gt_mm},
                    {"depth_rec_mm", row.depth_rec_mm},
                    {"depth_abs_diff_mm", row.depth_abs_diff_mm},
                    {"depth_error_pct", row.depth_error_pct},
                    {"circumference_scored", row.circumference_scored},
                    {"circumference_gt_mm", row.circumference_gt_mm},
                    {"circumference_rec_mm", row.circumference_rec_mm},
                    {"circumference_abs_diff_mm", row.circumference_abs_diff_mm},
                    {"circumference_error_pct", row.circumference_error_pct}});
  }
  return {{"available", f.available},
          {"gt_folds", f.gt_folds},
          {"visible", f.visible},
          {"matched", f.matched},
          {"matched_visible", f.matched_visible},
          {"failures", f.failures},
          {"rec_rings", f.rec_rings},
          {"rec_unmatched", f.rec_unmatched},
          {"scale", f.scale},
          {"scale_source", f.scale_source},
          {"scored_depth", f.scored_depth},
          {"scored_circumference", f.scored_circumference},
          {"depth_error_pct_mean", f.depth_error_pct_mean},
          {"depth_mad_mm", f.depth_mad_mm},
          {"circumference_error_pct_mean", f.circumference_error_pct_mean},
          {"circumference_mad_mm", f.circumference_mad_mm},
          {"rows", rows}};
}

nlohmann::json MotionJson(const MotionMetrics& m) {
  return {{"available", m.available},
          {"ref_index", m.ref_index},
          {"last_index", m.last_index},
          {"scale", m.scale},
          {"scale_source", m.scale_source},
          {"t_gt_mm", Vec(m.t_gt_mm)},
          {"t_est_mm", Vec(m.t_est_mm)},
          {"r_gt_deg", Vec(m.r_gt_deg)},
          {"r_est_deg", Vec(m.r_est_deg)},
          {"translation_gt_mm", m.translation_gt_mm},
          {"rotation_gt_deg", m.rotation_gt_deg},
          {"translation_error_mm", m.translation_error_mm},
          {"rotation_error_deg", m.rotation_error_deg},
          {"rotation_geodesic_error_deg", m.rotation_geodesic_error_deg},
          {"translation_error_pct", OptJson(m.translation_error_pct)},
          {"rotation_error_pct", OptJson(m.rotation_error_pct)}};
}

nlohmann::json DepthJson(const DepthMetrics& d) {
  return {{"available", d.available},
          {"estimates", d.estimates},
          {"frames_scored", d.frames_scored},
          {"estimates_unscored", d.estimates_unscored},
          {"cap_mm", d.cap_mm},
          {"abs_rel", d.abs_rel},
          {"rmse_mm", d.rmse_mm},
          {"delta_1_25", d.delta_1_25}};
}

// The frame times sit under "timings", the key that comparisons of runs leave out
// (tests/bench/compare_snapshots.py, tests/client/cli_test.py): they vary from run to run.
nlohmann::json FrontEndJson(const FrontEndMetrics& f) {
  return {{"available", f.available},
          {"frames", f.frames},
          {"frames_recorded", f.frames_recorded},
          {"lumen_found", f.lumen_found},
          {"lumen_found_pct", OptJson(f.lumen_found_pct)},
          {"lumen_truth_available", f.lumen_truth_available},
          {"lumen_right_radius_px", f.lumen_right_radius_px},
          {"lumen_truth_frames", f.lumen_truth_frames},
          {"lumen_right", f.lumen_right},
          {"lumen_right_pct", OptJson(f.lumen_right_pct)},
          {"lumen_centre_scored", f.lumen_centre_scored},
          {"lumen_centre_error_median_px", OptJson(f.lumen_centre_error_median_px)},
          {"lumen_centre_error_p90_px", OptJson(f.lumen_centre_error_p90_px)},
          {"posed", f.posed},
          {"posed_pct", OptJson(f.posed_pct)},
          {"recall_max_depth_mm", f.recall_max_depth_mm},
          {"fold_recall_gt", f.fold_recall_gt},
          {"fold_recall_matched", f.fold_recall_matched},
          {"fold_recall_pct", OptJson(f.fold_recall_pct)},
          {"fold_precision_rings", f.fold_precision_rings},
          {"fold_precision_matched", f.fold_precision_matched},
          {"fold_precision_pct", OptJson(f.fold_precision_pct)},
          {"timings",
           {{"frames_timed", f.frames_timed},
            {"frame_time_median_ms", OptJson(f.frame_time_median_ms)},
            {"frame_time_max_ms", OptJson(f.frame_time_max_ms)}}}};
}

nlohmann::json PoseConfidenceJson(const PoseConfidenceMetrics& p) {
  return {{"available", p.available},
          {"frames_scored", p.frames_scored},
          {"rho_rotation", OptJson(p.rho_rotation)},
          {"direction_scored", p.direction_scored},
          {"rho_direction", OptJson(p.rho_direction)},
          {"confidence_median", OptJson(p.confidence_median)},
          {"rotation_error_median_confident_deg", OptJson(p.rotation_error_median_confident_deg)},
          {"rotation_error_median_doubtful_deg", OptJson(p.rotation_error_median_doubtful_deg)}};
}

nlohmann::json ReferenceScaleJson(const ReferenceScaleMetrics& rs) {
  nlohmann::json segments = nlohmann::json::array();
  for (const ReferenceScaleSegment& s : rs.segments) {
    segments.push_back({{"reference_index", s.reference_index}, {"frames", s.frames}, {"scale", s.scale}});
  }
  return {{"available", rs.available},
          {"segments", segments},
          {"switches_scored", rs.switches_scored},
          {"drift_median_pct", OptJson(rs.drift_median_pct)},
          {"drift_max_pct", OptJson(rs.drift_max_pct)},
          {"last_to_first_ratio", OptJson(rs.last_to_first_ratio)}};
}

}  // namespace

std::string FormatPaperTables(const EvalReport& r) {
  return absl::StrCat(HeaderLines(r), FoldTable(r), MotionTable(r), TrajectorySection(r),
                      DenseDepthSection(r), FrontEndSection(r),
                      PoseConfidenceSection(r), ReferenceScaleSection(r), ModelPassSection(r));
}

std::string ReportToJson(const EvalReport& r) {
  nlohmann::json j;
  j["sequence"] = r.sequence;
  j["options"] = OptionsJson(r.options);
  j["trajectory"] = TrajectoryJson(r.trajectory);
  j["folds"] = FoldsJson(r.folds);
  j["motion"] = MotionJson(r.motion);
  j["depth"] = DepthJson(r.depth);
  j["front_end"] = FrontEndJson(r.front_end);
  j["pose_confidence"] = PoseConfidenceJson(r.pose_confidence);
  j["reference_scale"] = ReferenceScaleJson(r.reference_scale);
  const ModelPassMetrics& mp = r.model_pass;
  j["model_pass"] = {{"available", mp.available},     {"gt_seen", mp.gt_seen},
                     {"held_once", mp.held_once},     {"held_more", mp.held_more},
                     {"not_held", mp.not_held},       {"rings", mp.rings},
                     {"rings_unmatched", mp.rings_unmatched},
                     {"rings_not_scored", mp.rings_not_scored}};
  nlohmann::json rings = nlohmann::json::array();
  for (const ModelPassMetrics::Ring& ring : mp.ring_matches) {
    rings.push_back({{"label", ring.label},
                     {"first_frame", ring.first_frame},
                     {"gt_id", ring.gt_id ? nlohmann::json(*ring.gt_id) : nlohmann::json()}});
  }
  nlohmann::json seen = nlohmann::json::array();
  for (const ModelPassMetrics::Fold& f : mp.seen_folds) {
    seen.push_back({{"gt_id", f.gt_id}, {"held_by", f.held_by}});
  }
  j["model_pass"]["rings_matched"] = std::move(rings);
  j["model_pass"]["seen_folds"] = std::move(seen);
  return j.dump(2);
}

}  // namespace haustra::eval
