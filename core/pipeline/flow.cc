#include "core/pipeline/flow.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

namespace haustra {
namespace {

// The size whose longer side is at most max_side_px, with the aspect ratio of `size`.
cv::Size WorkingSize(cv::Size size, int max_side_px) {
  const int side = std::max(size.width, size.height);
  if (side <= max_side_px) return size;
  const double factor = static_cast<double>(max_side_px) / side;
  return {std::max(8, static_cast<int>(std::lround(size.width * factor))),
          std::max(8, static_cast<int>(std::lround(size.height * factor)))};
}

// Rescales the (dx, dy) of a flow computed at size `from` to displacements at size `to`.
void ScaleFlow(cv::Size to, cv::Size from, cv::Mat* flow) {
  cv::multiply(*flow, cv::Scalar(static_cast<double>(to.width) / from.width,
                                 static_cast<double>(to.height) / from.height),
               *flow);
}

}  // namespace

absl::Status FlowOptions::Validate() const {
  if (dis_preset != DisPreset::kUltrafast && dis_preset != DisPreset::kFast && dis_preset != DisPreset::kMedium)
    return absl::InvalidArgumentError("dis_preset must be ultrafast, fast or medium");
  if (max_side_px < 32) return absl::InvalidArgumentError("max_side_px must be >= 32");
  if (refinement_max_side_px < 32) return absl::InvalidArgumentError("refinement_max_side_px must be >= 32");
  if (patch_size_px < 4) return absl::InvalidArgumentError("patch_size_px must be >= 4");
  if (patch_stride_px < 1 || patch_stride_px > patch_size_px)
    return absl::InvalidArgumentError("patch_stride_px must be in [1, patch_size_px]");
  if (gradient_descent_iterations < 1) return absl::InvalidArgumentError("gradient_descent_iterations < 1");
  if (refinement_fixed_point_iterations < 0 || refinement_sor_iterations < 1)
    return absl::InvalidArgumentError("refinement iterations out of range");
  if (!(refinement_alpha >= 0.0f && refinement_delta >= 0.0f && refinement_gamma >= 0.0f))
    return absl::InvalidArgumentError("refinement weights must be >= 0");
  if (dis_finest_scale < -1 || dis_finest_scale > 6) return absl::InvalidArgumentError("dis_finest_scale must be in [-1, 6]");
  return absl::OkStatus();
}

namespace {

// The workspace's DIS instance (made anew when the preset changes), set up for these options.
cv::DISOpticalFlow* ConfiguredDis(const FlowOptions& options, FlowWorkspace* cache) {
  if (!cache->dis || cache->preset != options.dis_preset) {
    cache->dis = cv::DISOpticalFlow::create(static_cast<int>(options.dis_preset));
    cache->preset = options.dis_preset;
    cache->preset_finest_scale = cache->dis->getFinestScale();
  }
  cv::DISOpticalFlow* dis = cache->dis.get();
  dis->setFinestScale(options.dis_finest_scale >= 0 ? options.dis_finest_scale
                                                    : cache->preset_finest_scale);
  dis->setPatchSize(options.patch_size_px);
  dis->setPatchStride(options.patch_stride_px);
  dis->setGradientDescentIterations(options.gradient_descent_iterations);
  dis->setVariationalRefinementIterations(0);  // refined explicitly (RefineVariational)
  dis->setUseMeanNormalization(true);          // robust to the global brightness change
  dis->setUseSpatialPropagation(true);
  return dis;
}

// Eq. 8-9: minimises Brox et al.'s energy (gray and gradient constancy, smoothness, Charbonnier
// penalty) from *flow, which it replaces, at a working size of at most
// refinement_max_side_px (the refined flow is then of that size).
void RefineVariational(const FlowOptions& options, const cv::Mat& ref, const cv::Mat& tgt,
                       FlowWorkspace* cache, cv::Mat* flow) {
  if (!cache->refine) cache->refine = cv::VariationalRefinement::create();
  cv::VariationalRefinement* refine = cache->refine.get();
  refine->setFixedPointIterations(options.refinement_fixed_point_iterations);
  refine->setSorIterations(options.refinement_sor_iterations);
  refine->setAlpha(options.refinement_alpha);
  refine->setDelta(options.refinement_delta);
  refine->setGamma(options.refinement_gamma);
  const cv::Size refine_size = WorkingSize(ref.size(), options.refinement_max_side_px);
  if (refine_size != ref.size()) {
    cv::Mat ref_small, tgt_small, flow_small;
    cv::resize(ref, ref_small, refine_size, 0, 0, cv::INTER_AREA);
    cv::resize(tgt, tgt_small, refine_size, 0, 0, cv::INTER_AREA);
    cv::resize(*flow, flow_small, refine_size, 0, 0, cv::INTER_AREA);
    ScaleFlow(refine_size, flow->size(), &flow_small);
    refine->calc(ref_small, tgt_small, flow_small);  // initial estimate and output
    *flow = flow_small;
  } else {
    refine->calc(ref, tgt, *flow);  // flow is the initial estimate and the output
  }
}

}  // namespace

absl::StatusOr<cv::Mat> ComputeFlow(const cv::Mat& reference_gray, const cv::Mat& target_gray,
                                    const FlowOptions& options, const cv::Mat& initial_flow,
                                    FlowWorkspace* workspace) {
  auto flow = ComputeFlowField(reference_gray, target_gray, options, FlowField(initial_flow), workspace);
  if (!flow.ok()) return flow.status();
  return flow->AtInputResolution();
}

namespace {

// An ImageTurn with its cosine and sine computed once, for many points.
struct TurnMap {
  explicit TurnMap(const ImageTurn& turn)
      : c(std::cos(turn.angle_rad)), s(std::sin(turn.angle_rad)), centre(turn.centre_px) {}
  Eigen::Vector2d operator()(const Eigen::Vector2d& x) const {
    const Eigen::Vector2d d = x - centre;
    return centre + Eigen::Vector2d(c * d.x() - s * d.y(), s * d.x() + c * d.y());
  }
  double c, s;
  Eigen::Vector2d centre;
};

}  // namespace

Eigen::Vector2d ImageTurn::Apply(const Eigen::Vector2d& x) const { return TurnMap(*this)(x); }

void ComposeTurn(const ImageTurn& turn, FlowField* flow) {
  if (flow->empty()) return;
  const double sx = static_cast<double>(flow->input_size.width) / flow->field.cols;
  const double sy = static_cast<double>(flow->input_size.height) / flow->field.rows;
  const TurnMap map(turn);
  for (int i = 0; i < flow->field.rows; ++i) {
    cv::Vec2f* row = flow->field.ptr<cv::Vec2f>(i);
    const double y = (i + 0.5) * sy - 0.5;
    for (int j = 0; j < flow->field.cols; ++j) {
      const Eigen::Vector2d p((j + 0.5) * sx - 0.5, y);
      const Eigen::Vector2d q = map(p + Eigen::Vector2d(row[j][0], row[j][1])) - p;
      row[j] = cv::Vec2f(static_cast<float>(q.x()), static_cast<float>(q.y()));
    }
  }
}

namespace {

// The target (at `size`, a working copy of an input of `input` px) turned back by the turn:
// out(x) = target(turn(x)), every position mapped through input px as FlowField::At maps them.
cv::Mat TurnedBack(const cv::Mat& target, cv::Size input, const ImageTurn& turn) {
  const double sx = static_cast<double>(input.width) / target.cols;
  const double sy = static_cast<double>(input.height) / target.rows;
  // working -> input: x_in = s x_w + (s - 1) / 2; the turn in input px; and back.
  Eigen::Matrix3d to_input = Eigen::Matrix3d::Identity(), to_working, rotate = Eigen::Matrix3d::Identity();
  to_input(0, 0) = sx;
  to_input(1, 1) = sy;
  to_input(0, 2) = 0.5 * (sx - 1.0);
  to_input(1, 2) = 0.5 * (sy - 1.0);
  to_working = to_input.inverse();
  const TurnMap map(turn);
  rotate.topLeftCorner<2, 2>() << map.c, -map.s, map.s, map.c;
  rotate.topRightCorner<2, 1>() = map(Eigen::Vector2d::Zero());
  const Eigen::Matrix3d m = to_working * rotate * to_input;
  cv::Mat affine(2, 3, CV_64F);
  for (int r = 0; r < 2; ++r)
    for (int k = 0; k < 3; ++k) affine.at<double>(r, k) = m(r, k);
  cv::Mat out;
  cv::warpAffine(target, out, affine, target.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                 cv::BORDER_REPLICATE);
  return out;
}

}  // namespace

absl::StatusOr<FlowField> ComputeFlowField(const cv::Mat& reference_gray, const cv::Mat& target_gray,
                                           const FlowOptions& options, const FlowField& initial_flow,
                                           FlowWorkspace* workspace,
                                           const std::optional<ImageTurn>& target_turn) {
  if (auto s = options.Validate(); !s.ok()) return s;
  if (reference_gray.empty() || reference_gray.type() != CV_8UC1 || target_gray.type() != CV_8UC1 ||
      reference_gray.size() != target_gray.size()) {
    return absl::InvalidArgumentError("ComputeFlow needs two CV_8UC1 images of the same size");
  }
  if (!initial_flow.empty() && (initial_flow.field.type() != CV_32FC2 || initial_flow.input_size != reference_gray.size()))
    return absl::InvalidArgumentError("ComputeFlow: the initial flow must be a CV_32FC2 flow of the images' size");
  const cv::Size dis_size = WorkingSize(reference_gray.size(), options.max_side_px);
  cv::Mat ref, tgt;
  if (dis_size != reference_gray.size()) {
    cv::resize(reference_gray, ref, dis_size, 0, 0, cv::INTER_AREA);
    cv::resize(target_gray, tgt, dis_size, 0, 0, cv::INTER_AREA);
  } else {
    ref = reference_gray;
    tgt = target_gray;
  }
  const bool turned = target_turn && target_turn->angle_rad != 0.0;
  if (turned) tgt = TurnedBack(tgt, target_gray.size(), *target_turn);

  FlowWorkspace local;
  FlowWorkspace& cache = workspace != nullptr ? *workspace : local;
  cv::DISOpticalFlow* dis = ConfiguredDis(options, &cache);
  cv::Mat flow;
  if (!initial_flow.empty()) {
    // DIS takes a CV_32FC2 flow of the working size, in working px, as its start (downsampled
    // internally).
    if (dis_size != initial_flow.field.size()) {
      const bool larger = dis_size.width > initial_flow.field.cols;
      cv::resize(initial_flow.field, flow, dis_size, 0, 0, larger ? cv::INTER_LINEAR : cv::INTER_AREA);
    } else {
      flow = initial_flow.field.clone();
    }
    if (turned) {
      // The start against the turned-back target: p -> turn^-1(p + flow(p)) - p.
      FlowField start(std::move(flow), initial_flow.input_size);
      ComposeTurn(target_turn->Inverse(), &start);
      flow = std::move(start.field);
    }
    ScaleFlow(dis_size, initial_flow.input_size, &flow);
  }
  dis->calc(ref, tgt, flow);
  if (options.refinement_fixed_point_iterations > 0) {
    RefineVariational(options, ref, tgt, &cache, &flow);
  }
  // Displacements in input px, the field at its working size.
  if (flow.size() != reference_gray.size()) ScaleFlow(reference_gray.size(), flow.size(), &flow);
  FlowField out(std::move(flow), reference_gray.size());
  if (turned) ComposeTurn(*target_turn, &out);
  return out;
}

}  // namespace haustra
