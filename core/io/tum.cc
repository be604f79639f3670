#include "core/io/tum.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/io/files.h"

namespace haustra::io {
namespace {

// One non-comment line; line_number for the messages.
absl::StatusOr<PoseStamped> ParseTumLine(absl::string_view line, const std::string& path,
                                         int line_number) {
  std::vector<absl::string_view> fields =
      absl::StrSplit(line, absl::ByAnyChar(" \t,"), absl::SkipEmpty());
  if (fields.size() != 8) {
    return absl::InvalidArgumentError(absl::StrCat(
        path, " line ", line_number, ": expected 8 values \"timestamp tx ty tz qx qy qz qw\", got ",
        fields.size()));
  }
  double v[8];
  for (int i = 0; i < 8; ++i) {
    if (!internal::ParseDouble(fields[i], &v[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, " line ", line_number, ": not a number: \"", fields[i], "\""));
    }
  }
  Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);  // w, x, y, z
  const double norm = q.norm();
  if (std::abs(norm - 1.0) > 1e-3) {
    return absl::InvalidArgumentError(absl::StrCat(
        path, " line ", line_number, ": quaternion is not unit length (norm ", norm, ")"));
  }
  q.normalize();
  PoseStamped pose;
  pose.timestamp_s = v[0];
  pose.world_from_cam.linear() = q.toRotationMatrix();
  pose.world_from_cam.translation() = Eigen::Vector3d(v[1], v[2], v[3]);
  return pose;
}

}  // namespace

absl::StatusOr<std::vector<PoseStamped>> ReadTum(const std::string& path) {
  absl::StatusOr<std::vector<internal::DataLine>> lines = internal::ReadDataLines(path);
  if (!lines.ok()) return lines.status();
  std::vector<PoseStamped> poses;
  for (const auto& [line_number, line] : *lines) {
    absl::StatusOr<PoseStamped> pose = ParseTumLine(line, path, line_number);
    if (!pose.ok()) return pose.status();
    poses.push_back(*pose);
  }
  return poses;
}

absl::Status WriteTum(const std::string& path, const std::vector<PoseStamped>& poses,
                      const std::vector<std::string>& header_comments) {
  std::string out;
  for (const std::string& c : header_comments) absl::StrAppend(&out, "# ", c, "\n");
  for (const PoseStamped& p : poses) {
    Eigen::Quaterniond q(p.world_from_cam.rotation());
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1.0;
    const Eigen::Vector3d t = p.world_from_cam.translation();
    absl::StrAppend(
        &out, absl::StrFormat("%.9f %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", p.timestamp_s,
                              t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()));
  }
  return internal::WriteText(path, out);
}

}  // namespace haustra::io
