// Development tool: how good is the dense flow from frame 0 to later frames, against the true
// poses of a rendered sequence (issue 3's rotation error comes from here)?
//   flow_probe SEQUENCE_DIR [targets=4,8,16,32,49] [chain=0] [key=value...]
// Per target frame t: the median and the 90th percentile of the angular epipolar error
// (degrees) of the flow's rays on a grid of valid pixels under the true ref_from_target, and
// the rotation error (degrees) of the epipolar motion estimated from those rays (RANSAC +
// LM, EstimateEpipolarMotion) and of the LM refinement started from the true pose. chain=1 seeds
// each flow with the previous target's flow (every frame is computed). FlowOptions keys:
// preset, side, refine_side, fixed_point, sor, alpha, delta, gamma, iterations, stride, patch,
// finest; shade=F runs the flow on both images shading-normalised first (NormaliseShading, sigma
// F of the shorter side).
// Other modes: compose=1 (the flow from the reference is the previous one composed with a
// frame-to-frame flow), compose=2 (that composition seeds the direct flow), fill=1 (pixels
// outside the valid image take the nearest valid pixel's value), warm=1 with chain=1 (the
// pipeline's estimator: each frame's epipolar motion refined from the previous frame's;
// warm_iterations, warm_inlier; warm_forward=1 starts it from a forward motion), with the
// Cauchy cost of its pose and, per ring of image radius, cost(true pose) - cost(its pose):
// which rays pull it from the truth.
// compose=3 takes the rim (rays beyond hybrid_deg, default 50) from the composition and the
// rest from the direct flow; prewarp=1 warps each target onto the reference by the previous
// flow before the flow; maxang=DEG keeps only grid rays within DEG of the axis. oracle=DEG (with
// gt/depth) gives the rays beyond DEG the true flow: on a noise-free m2 (seed 3, 320 x 320) the
// warm chain's frame-49 rotation error is 0.49 deg with the rim left out (maxang=50) and 0.27
// with the true rim, so a right rim flow is worth having. Neither cv::findTransformECC (affine
// patches of the reference, each frame started from the previous frame's warp: rim error 22 ->
// 5 px, but ~60 ms per frame at 320 x 320) nor the variational refinement alone chained from the
// previous flow (the rim lags further: -32 px) gave it, nor derotating the target by the previous
// frame's rotation before the flow (the rim still -21 px; frame-49 error 0.49 -> 0.86 deg).
// When the sequence has gt/depth (haustra synth writes it unless --no-depth; bam_tune's cached
// renders have none), each target also prints the flow's error against the true flow (reference
// depth and true pose; only points whose true target is inside the valid image) in five rings
// of image radius: the mean radial and tangential error (px) and the median magnitude. Radial
// errors of a forward motion lie along the epipolar lines, so the epipolar error does not show
// them. What it found (issue 3): DIS underestimates the outer rings' outward flow, where the
// near wall is stretched as the capsule approaches it (m4 320 x 320, frame 0 -> 49: ring 3
// -21 px of ~35 px true, ring 0 +0.4 px); composing frame-to-frame flows keeps the outer rings
// (-3 px) but drifts in the centre (median 5.8 px), and neither a larger patch, the finest DIS
// level, shading normalisation nor filling the border removes it. The warm-started pose has
// a lower cost than the LM minimum nearest the truth, and only the outer two rings favour it,
// hence BamOptions::epipolar_grid_max_off_axis_deg. The rim from the composition (compose=3)
// and the pre-warped target (prewarp=1) both drift.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_split.h"
#include "core/common/heap.h"
#include "core/common/geometry.h"
#include "core/io/sequence_reader.h"
#include "core/pipeline/flow.h"
#include "core/pipeline/epipolar.h"
#include "core/pipeline/tracks.h"
#include "tests/bench/args.h"

namespace {

using haustra::bench::Arg;

// src warped by a flow: out(p) = src(p + flow(p)) (bilinear, replicated border).
cv::Mat WarpByFlow(const cv::Mat& src, const cv::Mat& flow) {
  cv::Mat map(flow.size(), CV_32FC2), out;
  for (int y = 0; y < flow.rows; ++y)
    for (int x = 0; x < flow.cols; ++x) map.at<cv::Vec2f>(y, x) = flow.at<cv::Vec2f>(y, x) + cv::Vec2f(x, y);
  cv::remap(src, out, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return out;
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * v.size()));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}

}  // namespace

int main(int argc, char** argv) {
  using namespace haustra;
  if (argc < 2) { std::fprintf(stderr, "usage: flow_probe SEQUENCE_DIR [key=value...]\n"); return 2; }
  cv::setNumThreads(1);
  RetainFreedHeap(kDefaultMallocRetainMib);  // as the server and `haustra eval` run
  auto seq = io::ReadSequence(argv[1]);
  if (!seq.ok() || !seq->gt_poses) { std::fprintf(stderr, "no sequence with poses at %s\n", argv[1]); return 1; }
  auto num = [&](const char* key, double def) { return std::stod(Arg(argc, argv, key, std::to_string(def))); };
  FlowOptions fo;
  fo.dis_preset = static_cast<DisPreset>(static_cast<int>(num("preset", static_cast<int>(fo.dis_preset))));
  fo.max_side_px = static_cast<int>(num("side", fo.max_side_px));
  fo.refinement_max_side_px = static_cast<int>(num("refine_side", fo.refinement_max_side_px));
  fo.refinement_fixed_point_iterations = static_cast<int>(num("fixed_point", fo.refinement_fixed_point_iterations));
  fo.refinement_sor_iterations = static_cast<int>(num("sor", fo.refinement_sor_iterations));
  fo.refinement_alpha = static_cast<float>(num("alpha", fo.refinement_alpha));
  fo.refinement_delta = static_cast<float>(num("delta", fo.refinement_delta));
  fo.refinement_gamma = static_cast<float>(num("gamma", fo.refinement_gamma));
  fo.gradient_descent_iterations = static_cast<int>(num("iterations", fo.gradient_descent_iterations));
  fo.patch_stride_px = static_cast<int>(num("stride", fo.patch_stride_px));
  fo.patch_size_px = static_cast<int>(num("patch", fo.patch_size_px));
  fo.dis_finest_scale = static_cast<int>(num("finest", fo.dis_finest_scale));
  const bool chain = num("chain", 0) != 0;
  // compose=1: the flow from the reference is the previous one composed with the frame-to-frame
  // flow (one flow per frame, short baselines); compose=2: that composition seeds the direct flow.
  const int compose = static_cast<int>(num("compose", 0));
  // warm=1: also the pipeline's warm-started estimator over every frame (needs chain=1).
  const bool warm_chain = num("warm", 0) != 0;
  // prewarp=1: each target is warped onto the reference by the previous flow first (every frame
  // is computed).
  const bool prewarp = num("prewarp", 0) != 0;
  // turn=G: the target turned back by G x its true roll before the flow (ComputeFlowField's
  // target_turn), the turn composed back.
  const double turn_gain = num("turn", 0.0);
  std::optional<Eigen::Isometry3d> warm_pose;
  std::vector<int> targets;
  for (auto s : absl::StrSplit(Arg(argc, argv, "targets", "4,8,16,32,49"), ',')) targets.push_back(std::stoi(std::string(s)));
  const int last = *std::max_element(targets.begin(), targets.end());

  const Camera& cam = seq->camera;
  const cv::Mat mask = cam.ValidMask();
  // fill=1: pixels outside the valid image take the value of the nearest valid pixel, so that
  // the image circle's static edge does not pin the flow near it to zero.
  cv::Mat fill_map;
  if (num("fill", 0) != 0) {
    cv::Mat sites = mask == 0, dist, labels;
    cv::distanceTransform(sites, dist, labels, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
    std::vector<cv::Point2f> where(static_cast<size_t>(mask.total()) + 1);
    for (int y = 0; y < mask.rows; ++y)
      for (int x = 0; x < mask.cols; ++x)
        if (mask.at<uint8_t>(y, x) != 0) where[labels.at<int>(y, x)] = cv::Point2f(x, y);
    fill_map.create(mask.size(), CV_32FC2);
    for (int y = 0; y < mask.rows; ++y)
      for (int x = 0; x < mask.cols; ++x) {
        const cv::Point2f p = mask.at<uint8_t>(y, x) != 0 ? cv::Point2f(x, y) : where[labels.at<int>(y, x)];
        fill_map.at<cv::Vec2f>(y, x) = cv::Vec2f(p.x, p.y);
      }
  }
  auto gray = [&](int i) {
    cv::Mat im = *io::ReadFrame(*seq, i), g;
    if (im.channels() == 3) cv::cvtColor(im, g, cv::COLOR_BGR2GRAY); else g = im;
    if (!fill_map.empty()) {
      cv::Mat f;
      cv::remap(g, f, fill_map, cv::noArray(), cv::INTER_NEAREST);
      g = f;
    }
    if (const double shade = num("shade", 0.0); shade > 0.0) g = NormaliseShading(g, shade);
    return g;
  };
  const cv::Mat ref = gray(0);
  cv::Mat ref_depth;
  if (seq->has_gt_depth) {
    if (auto d = io::ReadGtDepth(*seq, 0); d.ok()) ref_depth = *d;
  }
  // Degrees off the optical axis of a pixel's ray (0 when it does not unproject).
  auto off_axis_deg = [&](const Eigen::Vector2d& px) {
    return std::acos(cam.Unproject(px).value_or(Eigen::Vector3d::UnitZ()).normalized().z()) * 180.0 / M_PI;
  };
  // Ring of image radius about the image centre (0 .. kRings - 1).
  constexpr int kRings = 5;
  const Eigen::Vector2d centre_px(cam.width_px() / 2.0, cam.height_px() / 2.0);
  const double rim_px = 0.5 * std::min(cam.width_px(), cam.height_px());
  auto ring_of = [&](const Eigen::Vector2d& px) {
    return std::min(kRings - 1, static_cast<int>(kRings * (px - centre_px).norm() / rim_px));
  };
  const double step = std::max(2.0, 0.03 * std::min(cam.width_px(), cam.height_px()));
  std::vector<Eigen::Vector2d> grid;
  // maxang: only grid rays at most this far off the optical axis (degrees).
  const double max_angle_deg = num("maxang", 180.0);
  for (double y = step / 2; y < cam.height_px(); y += step)
    for (double x = step / 2; x < cam.width_px(); x += step)
      if (mask.at<uint8_t>(static_cast<int>(y), static_cast<int>(x)) != 0 && off_axis_deg({x, y}) <= max_angle_deg)
        grid.emplace_back(x, y);
  // The target pixel of the reference point at distance z along ray under the true
  // ref_from_target; nullopt unless it lies inside the valid target image.
  auto true_target_px = [&](const Eigen::Vector3d& ray, double z,
                            const Eigen::Isometry3d& ref_from_target) -> std::optional<Eigen::Vector2d> {
    if (!(z > 0)) return std::nullopt;
    const auto q = cam.Project(ref_from_target.inverse() * (ray.normalized() * z));
    if (!q || q->x() < 0 || q->y() < 0 || q->x() >= mask.cols - 1 || q->y() >= mask.rows - 1 ||
        mask.at<uint8_t>(static_cast<int>(q->y()), static_cast<int>(q->x())) == 0)
      return std::nullopt;
    return q;
  };
  EpipolarOptions eo;
  const Eigen::Isometry3d w0 = (*seq->gt_poses)[0].world_from_cam;
  cv::Mat flow;
  FlowWorkspace workspace, step_workspace;
  // compose=3: the rim (rays more than hybrid_deg off the axis) from the composition.
  cv::Mat composed_state, direct_state, rim_mask;
  if (compose == 3) {
    const double hybrid_deg = num("hybrid_deg", 50.0);
    rim_mask = cv::Mat(mask.size(), CV_8UC1, cv::Scalar(0));
    for (int y = 0; y < mask.rows; ++y)
      for (int x = 0; x < mask.cols; ++x)
        if (cam.Unproject(Eigen::Vector2d(x, y)) && off_axis_deg({x, y}) > hybrid_deg) rim_mask.at<uint8_t>(y, x) = 255;
  }
  cv::Mat previous = ref, last_step;
  double total_ms = 0.0;
  int computed = 0;
  std::printf("%4s %9s %9s %9s %9s %9s %8s\n", "t", "epi50deg", "epi90deg", "rotRANSAC", "rotLMgt", "tdir_deg", "ms");
  for (int t = 1; t <= last; ++t) {
    const bool wanted = std::find(targets.begin(), targets.end(), t) != targets.end();
    if (!chain && !compose && !prewarp && !wanted) continue;
    const cv::Mat tgt = gray(t);
    const auto t0 = std::chrono::steady_clock::now();
    absl::StatusOr<cv::Mat> f;
    if (compose) {
      auto step_flow = ComputeFlow(previous, tgt, fo, chain ? last_step : cv::Mat(), &step_workspace);
      if (!step_flow.ok()) return 1;
      last_step = *step_flow;
      const cv::Mat& base = compose == 3 ? composed_state : flow;
      const cv::Mat composed = base.empty() ? step_flow->clone() : cv::Mat(base + WarpByFlow(*step_flow, base));
      if (compose == 3) {
        // The direct (chained) flow inside hybrid_deg of the axis, the composition outside it.
        composed_state = composed;
        auto direct = ComputeFlow(ref, tgt, fo, direct_state, &workspace);
        if (!direct.ok()) return 1;
        direct_state = *direct;
        cv::Mat hybrid = direct->clone();
        composed.copyTo(hybrid, rim_mask);
        f = absl::StatusOr<cv::Mat>(hybrid);
      } else {
        f = compose == 2 ? ComputeFlow(ref, tgt, fo, composed, &workspace) : absl::StatusOr<cv::Mat>(composed);
      }
      previous = tgt;
    } else if (prewarp && !flow.empty()) {
      // The target warped onto the reference by the previous flow F0, the residual flow r from
      // the reference to it, then F(p) = r(p) + F0(p + r(p)).
      auto r = ComputeFlow(ref, WarpByFlow(tgt, flow), fo, cv::Mat(), &workspace);
      if (!r.ok()) return 1;
      f = absl::StatusOr<cv::Mat>(cv::Mat(*r + WarpByFlow(flow, *r)));
    } else if (turn_gain != 0.0) {
      // The target turned back by turn_gain x the true roll of ref_from_target (its twist about
      // the optical axis) before the flow, the turn composed back (BamOptions'
      // flow_turned_by_last_roll with an oracle roll).
      const double roll_rad = TwistAboutZRad((w0.inverse() * (*seq->gt_poses)[t].world_from_cam).rotation());
      auto field = ComputeFlowField(ref, tgt, fo, chain ? FlowField(flow) : FlowField(), &workspace,
                                    ImageTurn{-turn_gain * roll_rad, Eigen::Vector2d(cam.cx_px(), cam.cy_px())});
      f = field.ok() ? absl::StatusOr<cv::Mat>(field->AtInputResolution()) : absl::StatusOr<cv::Mat>(field.status());
    } else {
      f = ComputeFlow(ref, tgt, fo, chain ? flow : cv::Mat(), &workspace);
    }
    total_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ++computed;
    if (!f.ok()) { std::fprintf(stderr, "%s\n", std::string(f.status().message()).c_str()); return 1; }
    flow = *f;
    const Eigen::Isometry3d gt = w0.inverse() * (*seq->gt_poses)[t].world_from_cam;  // ref_from_target
    // The grid's rays in the reference and, through the flow, in the target.
    Points3d a, b;
    std::vector<int> ring;
    const double oracle_deg = num("oracle", 0.0);
    for (const auto& px : grid) {
      const cv::Vec2f d = flow.at<cv::Vec2f>(static_cast<int>(px.y()), static_cast<int>(px.x()));
      const auto ra = cam.Unproject(px);
      auto rb = cam.Unproject(px + Eigen::Vector2d(d[0], d[1]));
      if (oracle_deg > 0.0 && !ref_depth.empty() && ra && off_axis_deg(px) > oracle_deg) {
        // oracle=DEG: rays beyond DEG off the axis take the true flow (what would a right rim
        // flow give?); skipped where the true target leaves the image.
        const auto q = true_target_px(*ra, ref_depth.at<float>(static_cast<int>(px.y()), static_cast<int>(px.x())), gt);
        if (!q) continue;
        rb = cam.Unproject(*q);
      }
      if (!ra || !rb) continue;
      a.push_back(*ra);
      b.push_back(*rb);
      ring.push_back(ring_of(px));
    }
    double rot_warm = -1.0;
    if (warm_chain) {
      // The pipeline's estimator: each frame refined from the previous frame's motion (the
      // first from the RANSAC), BamOptions' epipolar settings.
      EpipolarOptions po;
      po.refine_iterations = static_cast<int>(num("warm_iterations", 5));
      po.refine_inlier_rad = num("warm_inlier", po.refine_inlier_rad);
      absl::StatusOr<EpipolarMotion> e = absl::FailedPreconditionError("none");
      if (!warm_pose && num("warm_forward", 0) != 0) {
        // warm_forward=1: the chain starts from no rotation and a forward translation, as the
        // pipeline's lumen start does, where the first frames' RANSAC finds nothing.
        Eigen::Isometry3d forward = Eigen::Isometry3d::Identity();
        forward.translation() = Eigen::Vector3d(0.0, 0.0, 1.0);
        warm_pose = forward;
      }
      if (warm_pose) e = RefineEpipolarFromStarts(a, b, {*warm_pose}, po);
      if (!e.ok() && e.status().code() != absl::StatusCode::kOutOfRange) e = EstimateEpipolarMotion(a, b, po);
      if (e.ok()) {
        warm_pose = e->ref_from_target_unit;
        rot_warm = RotationVector(warm_pose->linear().transpose() * gt.linear()).norm() * 180.0 / M_PI;
      }
    }
    if (!wanted) continue;
    if (warm_chain) std::printf("     warm chain rotation error %.3f deg\n", rot_warm);
    if (!ref_depth.empty()) {
      // The flow's error against the true flow (reference depth, true pose), per ring of the
      // image radius about the principal point: mean radial and tangential error (px) and the
      // median error magnitude; and near depth edges (occlusion of the wall by a fold).
      std::vector<double> ex[kRings], ey[kRings], rad[kRings], tan_[kRings], true_tan[kRings], mag[kRings], edge_mag, flat_mag;
      cv::Mat dx, dy;
      cv::Sobel(ref_depth, dx, CV_32F, 1, 0);
      cv::Sobel(ref_depth, dy, CV_32F, 0, 1);
      for (const auto& px : grid) {
        const int x = static_cast<int>(px.x()), y = static_cast<int>(px.y());
        const float d = ref_depth.at<float>(y, x);
        if (!(d > 0)) continue;
        const auto ray = cam.Unproject(Eigen::Vector2d(x, y));
        if (!ray) continue;
        const auto q = true_target_px(*ray, d, gt);
        if (!q) continue;
        const cv::Vec2f f = flow.at<cv::Vec2f>(y, x);
        const Eigen::Vector2d e = Eigen::Vector2d(x + f[0], y + f[1]) - *q;
        const Eigen::Vector2d u = (Eigen::Vector2d(x, y) - centre_px).normalized();
        const int k = ring_of(Eigen::Vector2d(x, y));
        rad[k].push_back(e.dot(u));
        ex[k].push_back(e.x());
        ey[k].push_back(e.y());
        tan_[k].push_back(e.x() * -u.y() + e.y() * u.x());
        const Eigen::Vector2d t = *q - Eigen::Vector2d(x, y);
        true_tan[k].push_back(t.x() * -u.y() + t.y() * u.x());
        mag[k].push_back(e.norm());
        const double g = std::hypot(dx.at<float>(y, x), dy.at<float>(y, x)) / 8.0 / d;  // relative depth change per px
        (g > 0.02 ? edge_mag : flat_mag).push_back(e.norm());
      }
      auto mean = [](const std::vector<double>& v) { double s = 0; for (double a : v) s += a; return v.empty() ? 0.0 : s / v.size(); };
      std::printf("     gt-flow px: ");
      for (int k = 0; k < kRings; ++k) std::printf("r%d rad %+.2f tan %+.2f |e| %.2f (%zu)  ", k, mean(rad[k]), mean(tan_[k]), Percentile(mag[k], 0.5), mag[k].size());
      std::printf("\n     true tangential px per ring:");
      for (int k = 0; k < kRings; ++k) std::printf("  r%d %+.2f", k, mean(true_tan[k]));
      std::printf("\n     mean error (x, y) px per ring:");
      for (int k = 0; k < kRings; ++k) std::printf("  r%d %+.2f %+.2f", k, mean(ex[k]), mean(ey[k]));
      std::printf("\n     edge |e| %.2f (%zu) flat %.2f (%zu)\n", Percentile(edge_mag, 0.5), edge_mag.size(), Percentile(flat_mag, 0.5), flat_mag.size());
    }
    std::vector<double> err;
    for (size_t i = 0; i < a.size(); ++i) err.push_back(std::abs(EpipolarAngleError(a[i], b[i], gt)) * 180.0 / M_PI);
    double rot_ransac = -1, tdir = -1;
    auto est = EstimateEpipolarMotion(a, b, eo);
    if (est.ok()) {
      rot_ransac = RotationVector(est->ref_from_target_unit.linear().transpose() * gt.linear()).norm() * 180.0 / M_PI;
      tdir = std::acos(std::clamp(est->ref_from_target_unit.translation().normalized().dot(gt.translation().normalized()), -1.0, 1.0)) * 180.0 / M_PI;
    }
    const Eigen::Isometry3d lm = RefineEpipolarMotion(a, b, gt, eo);
    // The Cauchy cost of ray i under a pose, and its sum.
    auto term = [&](size_t i, const Eigen::Isometry3d& pose) {
      const double e = EpipolarAngleError(a[i], b[i], pose) / eo.refine_inlier_rad;
      return std::log1p(e * e);
    };
    auto cost = [&](const Eigen::Isometry3d& pose) {
      double c = 0.0;
      for (size_t i = 0; i < a.size(); ++i) c += term(i, pose);
      return c;
    };
    const double rot_lm = RotationVector(lm.linear().transpose() * gt.linear()).norm() * 180.0 / M_PI;
    if (warm_pose) {
      // Which rings pull the warm pose from the truth: per ring, cost(true) - cost(warm).
      double gain[kRings] = {0, 0, 0, 0, 0};
      for (size_t i = 0; i < a.size(); ++i) gain[ring[i]] += term(i, gt) - term(i, *warm_pose);
      std::printf("     warm cost %.1f; cost(true) - cost(warm) per ring: %.1f %.1f %.1f %.1f %.1f\n", cost(*warm_pose),
                  gain[0], gain[1], gain[2], gain[3], gain[4]);
    }
    std::printf("%4d %9.3f %9.3f %9.3f %9.3f %9.2f %8.2f  cost gt %.1f lm %.1f ransac %.1f\n", t, Percentile(err, 0.5),
                Percentile(err, 0.9), rot_ransac, rot_lm, tdir, total_ms / computed, cost(gt), cost(lm),
                est.ok() ? cost(est->ref_from_target_unit) : -1.0);
  }
  return 0;
}
