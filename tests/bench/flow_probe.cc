// Development tool: how good is the dense flow from frame 0 to later frames, against the true
// poses of a rendered sequence (issue 3's rotation error comes from here)?
//   flow_probe SEQUENCE_DIR [targets=4,8,16,32,49] [chain=0] [key=value...]
// Per target frame t: the median and the 90th percentile of the angular epipolar error
// (degrees) of the flow's rays on a grid of valid pixels under the true ref_from_target, and
// the rotation error (degrees) of the epipolar motion estimated from those rays (RANSAC +
// LM, EstimateEpipolarMotion) and of the LM refinement started from the true pose. chain=1 seeds
// each flow with the previous target's flow (every frame is computed). FlowOptions keys:
// preset, side, refine_side, fixed_point, sor, alpha, delta, gamma, iterations, stride, patch,
// finest, shading.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_split.h"
#include "core/common/geometry.h"
#include "core/io/sequence.h"
#include "core/pipeline/flow.h"
#include "core/pipeline/motion.h"
#include "tests/bench/args.h"

namespace {

using haustra::bench::Arg;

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
  auto seq = io::ReadSequence(argv[1]);
  if (!seq.ok() || !seq->gt_poses) { std::fprintf(stderr, "no sequence with poses at %s\n", argv[1]); return 1; }
  auto num = [&](const char* key, double def) { return std::stod(Arg(argc, argv, key, std::to_string(def))); };
  FlowOptions fo;
  fo.dis_preset = static_cast<int>(num("preset", fo.dis_preset));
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
  fo.shading_sigma_fraction = num("shading", fo.shading_sigma_fraction);
  const bool chain = num("chain", 0) != 0;
  std::vector<int> targets;
  for (auto s : absl::StrSplit(Arg(argc, argv, "targets", "4,8,16,32,49"), ',')) targets.push_back(std::stoi(std::string(s)));
  const int last = *std::max_element(targets.begin(), targets.end());

  const Camera& cam = seq->camera;
  const cv::Mat mask = cam.ValidMask();
  auto gray = [&](int i) {
    cv::Mat im = *io::ReadFrame(*seq, i), g;
    if (im.channels() == 3) cv::cvtColor(im, g, cv::COLOR_BGR2GRAY); else g = im;
    return g;
  };
  const cv::Mat ref = gray(0);
  const double step = std::max(2.0, 0.03 * std::min(cam.width_px(), cam.height_px()));
  std::vector<Eigen::Vector2d> grid;
  for (double y = step / 2; y < cam.height_px(); y += step)
    for (double x = step / 2; x < cam.width_px(); x += step)
      if (mask.at<uint8_t>(static_cast<int>(y), static_cast<int>(x)) != 0) grid.emplace_back(x, y);
  EpipolarOptions eo;
  const Eigen::Isometry3d w0 = (*seq->gt_poses)[0].world_from_cam;
  cv::Mat flow;
  FlowWorkspace workspace;
  double total_ms = 0.0;
  int computed = 0;
  std::printf("%4s %9s %9s %9s %9s %9s %8s\n", "t", "epi50deg", "epi90deg", "rotRANSAC", "rotLMgt", "tdir_deg", "ms");
  for (int t = 1; t <= last; ++t) {
    const bool wanted = std::find(targets.begin(), targets.end(), t) != targets.end();
    if (!chain && !wanted) continue;
    const cv::Mat tgt = gray(t);
    const auto t0 = std::chrono::steady_clock::now();
    auto f = ComputeFlow(ref, tgt, fo, chain ? flow : cv::Mat(), &workspace);
    total_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ++computed;
    if (!f.ok()) { std::fprintf(stderr, "%s\n", std::string(f.status().message()).c_str()); return 1; }
    flow = *f;
    if (!wanted) continue;
    const Eigen::Isometry3d gt = w0.inverse() * (*seq->gt_poses)[t].world_from_cam;  // ref_from_target
    Points3d a, b;
    std::vector<double> err;
    for (const auto& px : grid) {
      const cv::Vec2f d = flow.at<cv::Vec2f>(static_cast<int>(px.y()), static_cast<int>(px.x()));
      const auto ra = cam.Unproject(px);
      const auto rb = cam.Unproject(px + Eigen::Vector2d(d[0], d[1]));
      if (!ra || !rb) continue;
      a.push_back(*ra);
      b.push_back(*rb);
      err.push_back(std::abs(EpipolarAngleError(*ra, *rb, gt)) * 180.0 / M_PI);
    }
    double rot_ransac = -1, tdir = -1;
    auto est = EstimateEpipolarMotion(a, b, eo);
    if (est.ok()) {
      rot_ransac = RotationVector(est->ref_from_target_unit.linear().transpose() * gt.linear()).norm() * 180.0 / M_PI;
      tdir = std::acos(std::clamp(est->ref_from_target_unit.translation().normalized().dot(gt.translation().normalized()), -1.0, 1.0)) * 180.0 / M_PI;
    }
    eo.cauchy_rounds = static_cast<int>(num("cauchy", 0));
    const Eigen::Isometry3d lm = RefineEpipolarMotion(a, b, gt, eo);
    auto cost = [&](const Eigen::Isometry3d& pose) {
      double c = 0.0;
      const double sg = eo.refine_inlier_rad;
      for (size_t i = 0; i < a.size(); ++i) {
        const double e = EpipolarAngleError(a[i], b[i], pose) / sg;
        c += std::log1p(e * e);
      }
      return c;
    };
    const double rot_lm = RotationVector(lm.linear().transpose() * gt.linear()).norm() * 180.0 / M_PI;
    std::printf("%4d %9.3f %9.3f %9.3f %9.3f %9.2f %8.2f  cost gt %.1f lm %.1f ransac %.1f\n", t, Percentile(err, 0.5),
                Percentile(err, 0.9), rot_ransac, rot_lm, tdir, total_ms / computed, cost(gt), cost(lm),
                est.ok() ? cost(est->ref_from_target_unit) : -1.0);
  }
  return 0;
}
