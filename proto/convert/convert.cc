#include "proto/convert/convert.h"

#include <algorithm>
#include <utility>

#include <google/protobuf/util/json_util.h>
#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"

namespace haustra::convert {
namespace {

v1::Vec2 ToVec2(const Eigen::Vector2d& p) {
  v1::Vec2 out;
  out.set_x(p.x());
  out.set_y(p.y());
  return out;
}

void SetVec3(const Eigen::Vector3d& p, v1::Vec3* out) {
  out->set_x(p.x());
  out->set_y(p.y());
  out->set_z(p.z());
}

Eigen::Vector2d FromVec2(const v1::Vec2& p) { return {p.x(), p.y()}; }
Eigen::Vector3d FromVec3(const v1::Vec3& p) { return {p.x(), p.y(), p.z()}; }

template <typename Repeated>
void AddPoints3(const Points3d& points, Repeated* out) {
  out->Reserve(static_cast<int>(points.size()));
  for (const Eigen::Vector3d& p : points) SetVec3(p, out->Add());
}

template <typename Repeated>
Points3d Points3From(const Repeated& in) {
  Points3d out;
  out.reserve(in.size());
  for (const v1::Vec3& p : in) out.push_back(FromVec3(p));
  return out;
}

v1::Scale ScaleOf(bool metric) { return metric ? v1::SCALE_METRIC : v1::SCALE_RELATIVE; }

absl::StatusOr<Eigen::Isometry3d> OptionalTransform(const v1::Transform& t, bool present) {
  if (!present) return Eigen::Isometry3d::Identity();
  return FromProto(t);
}

}  // namespace

void ToProto(const Eigen::Isometry3d& a_from_b, v1::Transform* out) {
  const Eigen::Matrix4d& m = a_from_b.matrix();
  out->mutable_m()->Reserve(16);
  for (int row = 0; row < 4; ++row) {
    for (int col = 0; col < 4; ++col) out->add_m(m(row, col));
  }
}

v1::Transform ToProto(const Eigen::Isometry3d& a_from_b) {
  v1::Transform out;
  ToProto(a_from_b, &out);
  return out;
}

absl::StatusOr<Eigen::Isometry3d> FromProto(const v1::Transform& transform) {
  if (transform.m_size() != 16) {
    return absl::InvalidArgumentError(
        absl::StrCat("a Transform needs 16 values (4 x 4 row-major), got ", transform.m_size()));
  }
  const auto& m = transform.m();
  if (m[12] != 0.0 || m[13] != 0.0 || m[14] != 0.0 || m[15] != 1.0) {
    return absl::InvalidArgumentError("a Transform's last row must be 0 0 0 1");
  }
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  for (int row = 0; row < 3; ++row) {
    for (int col = 0; col < 4; ++col) out.matrix()(row, col) = m[4 * row + col];
  }
  return out;
}

absl::StatusOr<v1::Camera> ToProto(const Camera& camera) {
  v1::Camera out;
  out.set_model(camera.model() == CameraModel::kKannalaBrandt ? v1::Camera::MODEL_KANNALA_BRANDT
                                                              : v1::Camera::MODEL_PINHOLE);
  out.set_width_px(camera.width_px());
  out.set_height_px(camera.height_px());
  out.set_fx_px(camera.fx_px());
  out.set_fy_px(camera.fy_px());
  out.set_cx_px(camera.cx_px());
  out.set_cy_px(camera.cy_px());
  for (double d : camera.distortion()) out.add_distortion(d);
  out.set_fov_deg(camera.has_explicit_fov() ? camera.fov_deg() : 0.0);
  if (!camera.mask().empty()) {
    std::vector<uchar> png;
    if (!cv::imencode(".png", camera.mask(), png)) {
      return absl::InternalError("cannot encode the camera mask as PNG");
    }
    out.set_mask_png(std::string(png.begin(), png.end()));
  }
  return out;
}

absl::StatusOr<Camera> FromProto(const v1::Camera& camera) {
  CameraModel model;
  switch (camera.model()) {
    case v1::Camera::MODEL_KANNALA_BRANDT: model = CameraModel::kKannalaBrandt; break;
    case v1::Camera::MODEL_PINHOLE: model = CameraModel::kPinhole; break;
    default:
      return absl::InvalidArgumentError(
          "camera.model must be MODEL_KANNALA_BRANDT or MODEL_PINHOLE");
  }
  if (model == CameraModel::kKannalaBrandt && camera.distortion_size() != 4) {
    return absl::InvalidArgumentError(absl::StrCat(
        "camera.distortion: MODEL_KANNALA_BRANDT needs exactly 4 values k1..k4 (all zeros for "
        "the equidistant projection), got ", camera.distortion_size()));
  }
  cv::Mat mask;
  if (!camera.mask_png().empty()) {
    const std::string& bytes = camera.mask_png();
    cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8UC1,
                const_cast<char*>(bytes.data()));
    mask = cv::imdecode(raw, cv::IMREAD_GRAYSCALE | cv::IMREAD_IGNORE_ORIENTATION);
    if (mask.empty()) {
      return absl::InvalidArgumentError("camera.mask_png is not a decodable 8-bit PNG");
    }
    if (mask.cols != camera.width_px() || mask.rows != camera.height_px()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "camera.mask_png is ", mask.cols, " x ", mask.rows, " px but the camera is ",
          camera.width_px(), " x ", camera.height_px()));
    }
  }
  std::vector<double> distortion(camera.distortion().begin(), camera.distortion().end());
  absl::StatusOr<Camera> out =
      Camera::Create(model, camera.width_px(), camera.height_px(), camera.fx_px(),
                     camera.fy_px(), camera.cx_px(), camera.cy_px(), std::move(distortion),
                     camera.fov_deg(), mask);
  if (!out.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("camera: ", out.status().message()));
  }
  return out;
}

v1::LightCalibration ToProto(const LightCalibration& light) {
  v1::LightCalibration out;
  out.set_c(light.c);
  out.set_gamma(light.gamma);
  SetVec3(light.light_offset_mm, out.mutable_light_offset_mm());
  out.set_albedo(light.albedo);
  return out;
}

absl::StatusOr<LightCalibration> FromProto(const v1::LightCalibration& light) {
  LightCalibration out;
  out.known = true;
  out.c = light.c();
  out.gamma = light.gamma() == 0.0 ? 1.0 : light.gamma();
  out.light_offset_mm = FromVec3(light.light_offset_mm());
  out.albedo = light.albedo() == 0.0 ? 1.0 : light.albedo();
  if (absl::Status s = out.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("config.light.", s.message()));
  }
  return out;
}

v1::PipelineOptions ToProto(const PipelineOptions& options) {
  v1::PipelineOptions out;
  out.set_depth_model(options.depth_model);
  out.set_seed(options.seed);
  out.set_min_common_label_fraction(options.min_common_label_fraction);
  out.set_dense_depth(options.dense_depth);
  return out;
}

absl::StatusOr<PipelineOptions> FromProto(const v1::PipelineOptions& options) {
  PipelineOptions out;
  if (!options.depth_model().empty()) out.depth_model = options.depth_model();
  if (options.has_seed()) out.seed = options.seed();
  if (options.has_min_common_label_fraction()) {
    out.min_common_label_fraction = options.min_common_label_fraction();
  }
  out.dense_depth = options.dense_depth();
  if (absl::Status s = out.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("options: ", s.message()));
  }
  return out;
}

v1::FrameStatus ToProto(FrameStatus status) {
  switch (status) {
    case FrameStatus::kOk: return v1::FRAME_STATUS_OK;
    case FrameStatus::kReference: return v1::FRAME_STATUS_REFERENCE;
    case FrameStatus::kNoLumen: return v1::FRAME_STATUS_NO_LUMEN;
    case FrameStatus::kNoContours: return v1::FRAME_STATUS_NO_CONTOURS;
    case FrameStatus::kTrackingLost: return v1::FRAME_STATUS_TRACKING_LOST;
    case FrameStatus::kBadImage: return v1::FRAME_STATUS_BAD_IMAGE;
  }
  return v1::FRAME_STATUS_UNSPECIFIED;
}

v1::MotionSource ToProto(MotionSource source) {
  switch (source) {
    case MotionSource::kNone: return v1::MOTION_SOURCE_UNSPECIFIED;
    case MotionSource::kEpipolar: return v1::MOTION_SOURCE_EPIPOLAR;
    case MotionSource::kRegistration3d: return v1::MOTION_SOURCE_REGISTRATION_3D;
    case MotionSource::kEpipolarRegistrationLength: return v1::MOTION_SOURCE_EPIPOLAR_REGISTRATION_LENGTH;
  }
  return v1::MOTION_SOURCE_UNSPECIFIED;
}

v1::MotionFailure ToProto(MotionFailure failure) {
  switch (failure) {
    case MotionFailure::kNone: return v1::MOTION_FAILURE_UNSPECIFIED;
    case MotionFailure::kNoCommonFold: return v1::MOTION_FAILURE_NO_COMMON_FOLD;
    case MotionFailure::kTooFewCorrespondences: return v1::MOTION_FAILURE_TOO_FEW_CORRESPONDENCES;
    case MotionFailure::kTooFewRegistrationInliers: return v1::MOTION_FAILURE_TOO_FEW_REGISTRATION_INLIERS;
    case MotionFailure::kParallaxTooSmall: return v1::MOTION_FAILURE_PARALLAX_TOO_SMALL;
    case MotionFailure::kTooFewEpipolarInliers: return v1::MOTION_FAILURE_TOO_FEW_EPIPOLAR_INLIERS;
    case MotionFailure::kTooFewScalePoints: return v1::MOTION_FAILURE_TOO_FEW_SCALE_POINTS;
    case MotionFailure::kInlierFractionTooLow: return v1::MOTION_FAILURE_INLIER_FRACTION_TOO_LOW;
    case MotionFailure::kRegistrationDisagrees: return v1::MOTION_FAILURE_REGISTRATION_DISAGREES;
  }
  return v1::MOTION_FAILURE_UNSPECIFIED;
}

v1::ReferenceReason ToProto(ReferenceReason reason) {
  switch (reason) {
    case ReferenceReason::kNone: return v1::REFERENCE_REASON_UNSPECIFIED;
    case ReferenceReason::kFirst: return v1::REFERENCE_REASON_FIRST;
    case ReferenceReason::kFewCommonFolds: return v1::REFERENCE_REASON_FEW_COMMON_FOLDS;
    case ReferenceReason::kEpipolarLost: return v1::REFERENCE_REASON_EPIPOLAR_LOST;
    case ReferenceReason::kRelocalised: return v1::REFERENCE_REASON_RELOCALISED;
  }
  return v1::REFERENCE_REASON_UNSPECIFIED;
}

MotionSource MotionSourceFromProto(v1::MotionSource source) {
  switch (source) {
    case v1::MOTION_SOURCE_EPIPOLAR: return MotionSource::kEpipolar;
    case v1::MOTION_SOURCE_REGISTRATION_3D: return MotionSource::kRegistration3d;
    case v1::MOTION_SOURCE_EPIPOLAR_REGISTRATION_LENGTH: return MotionSource::kEpipolarRegistrationLength;
    default: return MotionSource::kNone;
  }
}

MotionFailure MotionFailureFromProto(v1::MotionFailure failure) {
  switch (failure) {
    case v1::MOTION_FAILURE_NO_COMMON_FOLD: return MotionFailure::kNoCommonFold;
    case v1::MOTION_FAILURE_TOO_FEW_CORRESPONDENCES: return MotionFailure::kTooFewCorrespondences;
    case v1::MOTION_FAILURE_TOO_FEW_REGISTRATION_INLIERS: return MotionFailure::kTooFewRegistrationInliers;
    case v1::MOTION_FAILURE_PARALLAX_TOO_SMALL: return MotionFailure::kParallaxTooSmall;
    case v1::MOTION_FAILURE_TOO_FEW_EPIPOLAR_INLIERS: return MotionFailure::kTooFewEpipolarInliers;
    case v1::MOTION_FAILURE_TOO_FEW_SCALE_POINTS: return MotionFailure::kTooFewScalePoints;
    case v1::MOTION_FAILURE_INLIER_FRACTION_TOO_LOW: return MotionFailure::kInlierFractionTooLow;
    case v1::MOTION_FAILURE_REGISTRATION_DISAGREES: return MotionFailure::kRegistrationDisagrees;
    default: return MotionFailure::kNone;
  }
}

ReferenceReason ReferenceReasonFromProto(v1::ReferenceReason reason) {
  switch (reason) {
    case v1::REFERENCE_REASON_FIRST: return ReferenceReason::kFirst;
    case v1::REFERENCE_REASON_FEW_COMMON_FOLDS: return ReferenceReason::kFewCommonFolds;
    case v1::REFERENCE_REASON_EPIPOLAR_LOST: return ReferenceReason::kEpipolarLost;
    case v1::REFERENCE_REASON_RELOCALISED: return ReferenceReason::kRelocalised;
    default: return ReferenceReason::kNone;
  }
}

v1::FrameUpdate ToProto(const FrameResult& r) {
  v1::FrameUpdate out;
  out.set_index(r.index);
  out.set_timestamp_s(r.timestamp_s);
  out.set_status(ToProto(r.status));
  out.set_message(r.message);

  v1::Lumen* lumen = out.mutable_lumen();
  lumen->set_found(r.lumen.found);
  *lumen->mutable_centre_px() = ToVec2(r.lumen.centre_px);
  lumen->set_area_px(r.lumen.area_px);
  lumen->set_mean_gray(r.lumen.mean_gray);
  lumen->set_confidence(r.lumen.confidence);
  lumen->mutable_outline_px()->Reserve(static_cast<int>(r.lumen.outline_px.size()));
  for (const Eigen::Vector2d& p : r.lumen.outline_px) *lumen->add_outline_px() = ToVec2(p);

  out.mutable_contours()->Reserve(static_cast<int>(r.contours.size()));
  for (const FoldContour& c : r.contours) {
    v1::FoldContour* pc = out.add_contours();
    pc->set_label(c.label);
    pc->set_closed(c.closed);
    pc->mutable_points_px()->Reserve(static_cast<int>(c.points_px.size()));
    for (const Eigen::Vector2d& p : c.points_px) *pc->add_points_px() = ToVec2(p);
    AddPoints3(c.points_ref_mm, pc->mutable_points_ref_mm());
    AddPoints3(c.points_world_mm, pc->mutable_points_world_mm());
    AddPoints3(c.points_cam_mm, pc->mutable_points_cam_mm());
  }

  out.set_has_pose(r.has_pose);
  out.set_reference_index(r.reference_index);
  *out.mutable_ref_from_frame() = ToProto(r.ref_from_frame);
  *out.mutable_world_from_frame() = ToProto(r.world_from_frame);
  out.set_omega_residual_mm(r.omega_residual_mm);
  out.set_omega_inliers(r.omega_inliers);
  out.set_pose_confidence(r.pose_confidence);
  out.set_pose_rotation_sigma_deg(r.pose_rotation_sigma_deg);
  out.set_pose_direction_sigma_deg(r.pose_direction_sigma_deg);
  out.set_travel_distance_mm(r.travel_distance_mm);
  out.set_distance_from_start_mm(r.distance_from_start_mm);
  out.set_best_omega_index(r.best_omega_index);
  *out.mutable_best_ref_from_frame() = ToProto(r.best_ref_from_frame);
  out.set_best_omega_residual_mm(r.best_omega_residual_mm);
  out.set_motion_source(ToProto(r.motion_source));
  out.set_epipolar_failure(ToProto(r.epipolar_failure));
  out.set_registration_failure(ToProto(r.registration_failure));
  out.set_reference_reason(ToProto(r.reference_reason));
  out.set_scale(ScaleOf(r.metric_scale));
  for (const StageTiming& t : r.timings) {
    v1::StageTiming* pt = out.add_timings();
    pt->set_stage(t.stage);
    pt->set_ms(t.ms);
  }
  if (!r.depth_mm.empty() && r.depth_mm.type() == CV_32FC1) {
    v1::DepthMap* depth = out.mutable_depth();
    depth->set_width_px(r.depth_mm.cols);
    depth->set_height_px(r.depth_mm.rows);
    depth->mutable_ray_distance_mm()->Reserve(static_cast<int>(r.depth_mm.total()));
    for (int y = 0; y < r.depth_mm.rows; ++y) {
      const float* row = r.depth_mm.ptr<float>(y);
      for (int x = 0; x < r.depth_mm.cols; ++x) depth->add_ray_distance_mm(row[x]);
    }
  }
  return out;
}

v1::FrameUpdate ErrorUpdate(int64_t index, double timestamp_s, const absl::Status& error) {
  v1::FrameUpdate out;
  out.set_index(index);
  out.set_timestamp_s(timestamp_s);
  out.set_status(v1::FRAME_STATUS_ERROR);
  out.set_message(std::string(error.message()));
  out.mutable_error()->set_code(static_cast<int32_t>(error.code()));
  out.mutable_error()->set_message(std::string(error.message()));
  out.set_best_omega_index(-1);
  // No pose: identities, so that every Transform has its 16 values.
  *out.mutable_ref_from_frame() = ToProto(Eigen::Isometry3d::Identity());
  *out.mutable_world_from_frame() = ToProto(Eigen::Isometry3d::Identity());
  *out.mutable_best_ref_from_frame() = ToProto(Eigen::Isometry3d::Identity());
  return out;
}

absl::StatusOr<FrameResult> FromProto(const v1::FrameUpdate& u) {
  FrameResult r;
  r.index = u.index();
  r.timestamp_s = u.timestamp_s();
  switch (u.status()) {
    case v1::FRAME_STATUS_OK: r.status = FrameStatus::kOk; break;
    case v1::FRAME_STATUS_REFERENCE: r.status = FrameStatus::kReference; break;
    case v1::FRAME_STATUS_NO_LUMEN: r.status = FrameStatus::kNoLumen; break;
    case v1::FRAME_STATUS_NO_CONTOURS: r.status = FrameStatus::kNoContours; break;
    case v1::FRAME_STATUS_TRACKING_LOST: r.status = FrameStatus::kTrackingLost; break;
    case v1::FRAME_STATUS_BAD_IMAGE: r.status = FrameStatus::kBadImage; break;
    case v1::FRAME_STATUS_ERROR: r.status = FrameStatus::kBadImage; break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("frame ", u.index(), ": unknown status ", static_cast<int>(u.status())));
  }
  r.message = u.message();
  r.lumen.found = u.lumen().found();
  r.lumen.centre_px = FromVec2(u.lumen().centre_px());
  r.lumen.area_px = u.lumen().area_px();
  r.lumen.mean_gray = u.lumen().mean_gray();
  r.lumen.confidence = u.lumen().confidence();
  for (const v1::Vec2& p : u.lumen().outline_px()) r.lumen.outline_px.push_back(FromVec2(p));
  r.contours.reserve(u.contours_size());
  for (const v1::FoldContour& pc : u.contours()) {
    FoldContour c;
    c.label = pc.label();
    c.closed = pc.closed();
    for (const v1::Vec2& p : pc.points_px()) c.points_px.push_back(FromVec2(p));
    c.points_ref_mm = Points3From(pc.points_ref_mm());
    c.points_world_mm = Points3From(pc.points_world_mm());
    c.points_cam_mm = Points3From(pc.points_cam_mm());
    r.contours.push_back(std::move(c));
  }
  r.has_pose = u.has_pose();
  r.reference_index = u.reference_index();
  absl::StatusOr<Eigen::Isometry3d> t = OptionalTransform(u.ref_from_frame(), u.has_ref_from_frame());
  if (!t.ok()) return t.status();
  r.ref_from_frame = *t;
  t = OptionalTransform(u.world_from_frame(), u.has_world_from_frame());
  if (!t.ok()) return t.status();
  r.world_from_frame = *t;
  r.omega_residual_mm = u.omega_residual_mm();
  r.omega_inliers = u.omega_inliers();
  r.pose_confidence = u.pose_confidence();
  r.pose_rotation_sigma_deg = u.pose_rotation_sigma_deg();
  r.pose_direction_sigma_deg = u.pose_direction_sigma_deg();
  r.travel_distance_mm = u.travel_distance_mm();
  r.distance_from_start_mm = u.distance_from_start_mm();
  r.motion_source = MotionSourceFromProto(u.motion_source());
  r.epipolar_failure = MotionFailureFromProto(u.epipolar_failure());
  r.registration_failure = MotionFailureFromProto(u.registration_failure());
  r.reference_reason = ReferenceReasonFromProto(u.reference_reason());
  r.best_omega_index = u.best_omega_index();
  t = OptionalTransform(u.best_ref_from_frame(), u.has_best_ref_from_frame());
  if (!t.ok()) return t.status();
  r.best_ref_from_frame = *t;
  r.best_omega_residual_mm = u.best_omega_residual_mm();
  r.metric_scale = u.scale() == v1::SCALE_METRIC;
  for (const v1::StageTiming& pt : u.timings()) r.timings.push_back({pt.stage(), pt.ms()});
  if (u.has_depth()) {
    const v1::DepthMap& d = u.depth();
    if (static_cast<int64_t>(d.width_px()) * d.height_px() != d.ray_distance_mm_size()) {
      return absl::InvalidArgumentError(absl::StrCat("frame ", u.index(), ": depth map has ",
                                                     d.ray_distance_mm_size(), " values for ",
                                                     d.width_px(), " x ", d.height_px()));
    }
    r.depth_mm = cv::Mat(d.height_px(), d.width_px(), CV_32FC1);
    std::copy(d.ray_distance_mm().begin(), d.ray_distance_mm().end(), r.depth_mm.ptr<float>());
  }
  return r;
}

std::string ToJsonLine(const v1::FrameUpdate& update) {
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = false;
  options.always_print_primitive_fields = true;
  options.preserve_proto_field_names = true;
  std::string out;
  // Printing a well-formed message cannot fail.
  (void)google::protobuf::util::MessageToJsonString(update, &out, options);
  return out;
}

void ToProto(const RegisteredFold& fold, v1::RegisteredFold* out) {
  out->set_label(fold.label);
  AddPoints3(fold.points_world_mm, out->mutable_points_world_mm());
  out->set_circumference_mm(fold.circumference_mm);
  out->set_closed(fold.closed);
  out->set_first_frame(fold.first_frame);
  out->set_last_frame(fold.last_frame);
  out->set_observations(fold.observations);
  out->set_confidence(std::max(0.0, fold.confidence));
}

void ToProto(const TrajectoryPoint& point, v1::TrajectoryPoint* out) {
  out->set_index(point.index);
  out->set_timestamp_s(point.timestamp_s);
  ToProto(point.world_from_frame, out->mutable_world_from_frame());
}

ModelChunks ToChunks(const ReconstructionModel& model, const std::string& session_id,
                     int64_t next_frame_index, int64_t max_chunk_bytes,
                     int64_t max_trajectory_points) {
  // The model's trajectory may already be strided (Reconstructor::Model(max_trajectory_points));
  // within the limit, this stride is then 1.
  const int64_t held = static_cast<int64_t>(model.trajectory.size());
  const int64_t stride = TrajectoryStride(held, max_trajectory_points);
  const std::vector<int64_t> sent = StridedIndices(held, stride);
  const int64_t poses = std::max(model.session_pose_count, held);
  const int64_t total_stride = std::max<int64_t>(model.trajectory_stride, 1) * stride;
  ModelChunks out;
  out.arena = std::make_unique<google::protobuf::Arena>();
  auto new_chunk = [&]() {
    out.chunks.push_back(google::protobuf::Arena::CreateMessage<v1::ModelChunk>(out.arena.get()));
    return out.chunks.back();
  };
  v1::ModelChunk* chunk = new_chunk();
  v1::ModelHeader* header = chunk->mutable_header();
  header->set_session_id(session_id);
  header->set_scale(ScaleOf(model.metric_scale));
  header->set_fold_count(static_cast<int64_t>(model.folds.size()));
  header->set_trajectory_count(static_cast<int64_t>(sent.size()));
  header->set_trajectory_stride(total_stride);
  header->set_session_pose_count(poses);
  header->set_next_frame_index(next_frame_index);
  header->set_travel_distance_mm(model.travel_distance_mm);
  header->set_distance_from_start_mm(model.distance_from_start_mm);
  int64_t bytes = static_cast<int64_t>(chunk->ByteSizeLong());
  bool chunk_has_item = false;
  // Each item is built in the current chunk; when it overflows a chunk that holds others, it
  // moves to a new one (the same arena: the pointer moves, not the message).
  auto place = [&](auto repeated_of, auto* item) {
    const int64_t item_bytes = static_cast<int64_t>(item->ByteSizeLong()) + 8;  // + tag, length
    if (chunk_has_item && bytes + item_bytes > max_chunk_bytes) {
      auto* moved = repeated_of(chunk)->UnsafeArenaReleaseLast();
      chunk = new_chunk();
      repeated_of(chunk)->UnsafeArenaAddAllocated(moved);
      bytes = 0;
    }
    bytes += item_bytes;
    chunk_has_item = true;
  };
  for (const RegisteredFold& fold : model.folds) {
    v1::RegisteredFold* p = chunk->add_folds();
    ToProto(fold, p);
    place([](v1::ModelChunk* c) { return c->mutable_folds(); }, p);
  }
  for (int64_t i : sent) {
    v1::TrajectoryPoint* p = chunk->add_trajectory();
    ToProto(model.trajectory[static_cast<size_t>(i)], p);
    place([](v1::ModelChunk* c) { return c->mutable_trajectory(); }, p);
  }
  return out;
}

absl::StatusOr<ReconstructionModel> FromChunks(const std::vector<v1::ModelChunk>& chunks) {
  if (chunks.empty() || !chunks[0].has_header()) {
    return absl::InvalidArgumentError("the model's first chunk must carry the header");
  }
  const v1::ModelHeader& header = chunks[0].header();
  ReconstructionModel model;
  model.metric_scale = header.scale() == v1::SCALE_METRIC;
  model.travel_distance_mm = header.travel_distance_mm();
  model.distance_from_start_mm = header.distance_from_start_mm();
  model.trajectory_stride = std::max<int64_t>(header.trajectory_stride(), 1);
  model.session_pose_count = header.session_pose_count();
  for (const v1::ModelChunk& chunk : chunks) {
    for (const v1::RegisteredFold& pf : chunk.folds()) {
      RegisteredFold f;
      f.label = pf.label();
      f.points_world_mm = Points3From(pf.points_world_mm());
      f.circumference_mm = pf.circumference_mm();
      f.closed = pf.closed();
      f.first_frame = pf.first_frame();
      f.last_frame = pf.last_frame();
      f.observations = pf.observations();
      f.confidence = pf.confidence();
      model.folds.push_back(std::move(f));
    }
    for (const v1::TrajectoryPoint& pp : chunk.trajectory()) {
      TrajectoryPoint p;
      p.index = pp.index();
      p.timestamp_s = pp.timestamp_s();
      absl::StatusOr<Eigen::Isometry3d> t = FromProto(pp.world_from_frame());
      if (!t.ok()) return t.status();
      p.world_from_frame = *t;
      model.trajectory.push_back(p);
    }
  }
  if (static_cast<int64_t>(model.folds.size()) != header.fold_count() ||
      static_cast<int64_t>(model.trajectory.size()) != header.trajectory_count()) {
    return absl::DataLossError(absl::StrCat(
        "model chunks hold ", model.folds.size(), " folds and ", model.trajectory.size(),
        " trajectory points; the header announced ", header.fold_count(), " and ",
        header.trajectory_count()));
  }
  return model;
}

}  // namespace haustra::convert
