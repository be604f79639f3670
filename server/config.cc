#include "server/config.h"

#include <algorithm>
#include <string>
#include <thread>

#include "absl/strings/str_cat.h"

namespace haustra::server {

absl::Status Limits::Validate() const {
  if (max_message_bytes < 1024 || max_message_bytes > (int64_t{1} << 31) - 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_message_bytes must be in [1024, 2^31 - 1], got ", max_message_bytes));
  }
  if (max_image_width_px < 1 || max_image_height_px < 1 || max_image_width_px > 65535 ||
      max_image_height_px > 65535) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_image_width_px / max_image_height_px must be in [1, 65535], got ",
        max_image_width_px, " / ", max_image_height_px));
  }
  if (max_sessions < 1) {
    return absl::InvalidArgumentError(absl::StrCat("max_sessions must be >= 1, got ", max_sessions));
  }
  if (max_frames_in_flight < 1 || max_frames_in_flight > 1024) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_frames_in_flight must be in [1, 1024], got ", max_frames_in_flight));
  }
  if (!(idle_timeout_s > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("idle_timeout_s must be > 0, got ", idle_timeout_s));
  }
  if (model_chunk_bytes < 4096 || model_chunk_bytes > max_message_bytes) {
    return absl::InvalidArgumentError(absl::StrCat(
        "model_chunk_bytes must be in [4096, max_message_bytes], got ", model_chunk_bytes));
  }
  if (resume_window < 0 || resume_window > 4096) {
    return absl::InvalidArgumentError(
        absl::StrCat("resume_window must be in [0, 4096], got ", resume_window));
  }
  if (!(first_message_timeout_s > 0.0 && first_message_timeout_s <= 3600.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "first_message_timeout_s must be in (0, 3600], got ", first_message_timeout_s));
  }
  if (!(keepalive_time_s >= 1.0 && keepalive_time_s <= 7200.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("keepalive_time_s must be in [1, 7200], got ", keepalive_time_s));
  }
  if (!(admission_target_utilization >= 0.0 && admission_target_utilization <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "admission_target_utilization must be in [0, 1], got ", admission_target_utilization));
  }
  if (!(admission_assumed_fps > 0.0 && admission_assumed_fps <= 120.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("admission_assumed_fps must be in (0, 120], got ", admission_assumed_fps));
  }
  if (max_model_trajectory_points < 2 || max_model_trajectory_points > 10'000'000) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_model_trajectory_points must be in [2, 10000000], got ", max_model_trajectory_points));
  }
  if (!(keepalive_timeout_s >= 1.0 && keepalive_timeout_s <= 600.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("keepalive_timeout_s must be in [1, 600], got ", keepalive_timeout_s));
  }
  return absl::OkStatus();
}

absl::Status ServerConfig::Validate() const {
  if (listen_address.empty() || listen_address.find(':') == std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen address must be HOST:PORT, got \"", listen_address, "\""));
  }
  if (absl::Status s = limits.Validate(); !s.ok()) return s;
  if (worker_threads < 0 || worker_threads > 256) {
    return absl::InvalidArgumentError(
        absl::StrCat("worker_threads must be in [0, 256], got ", worker_threads));
  }
  if (malloc_retain_mib < 0 || malloc_retain_mib > 2047) {  // mallopt takes the bytes as an int
    return absl::InvalidArgumentError(
        absl::StrCat("malloc_retain_mib must be in [0, 2047], got ", malloc_retain_mib));
  }
  if (malloc_arenas < 0 || malloc_arenas > 256) {
    return absl::InvalidArgumentError(
        absl::StrCat("malloc_arenas must be in [0, 256], got ", malloc_arenas));
  }
  if (warm_up_frames < 0 || warm_up_frames > 100) {
    return absl::InvalidArgumentError(
        absl::StrCat("warm_up_frames must be in [0, 100], got ", warm_up_frames));
  }
  if (opencv_threads < 0 || opencv_threads > 256) {
    return absl::InvalidArgumentError(
        absl::StrCat("opencv_threads must be in [0, 256], got ", opencv_threads));
  }
  if (!(shutdown_grace_s >= 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("shutdown_grace_s must be >= 0, got ", shutdown_grace_s));
  }
  static constexpr const char* kLevels[] = {"trace", "debug", "info",    "warn",
                                            "error", "critical", "off"};
  bool level_ok = false;
  for (const char* level : kLevels) level_ok = level_ok || log_level == level;
  if (!level_ok) {
    return absl::InvalidArgumentError(absl::StrCat(
        "log level must be trace, debug, info, warn, error, critical or off, got \"", log_level,
        "\""));
  }
  return security.Validate();
}

int ServerConfig::ResolvedWorkerThreads() const {
  return worker_threads > 0 ? worker_threads
                            : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
}

}  // namespace haustra::server
