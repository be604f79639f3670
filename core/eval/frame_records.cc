#include "core/eval/frame_records.h"

#include <fstream>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"

namespace haustra::eval {
namespace {

// A proto3 JSON double: a number, or a string for the values JSON has no number for.
double JsonDouble(const nlohmann::json& v) {
  if (v.is_string()) return std::stod(v.get<std::string>());
  return v.get<double>();
}

// A proto3 JSON int64: a string of digits, or a number.
int64_t JsonInt64(const nlohmann::json& v) {
  if (v.is_string()) return std::stoll(v.get<std::string>());
  return v.get<int64_t>();
}

// One line's object; nlohmann's type errors become the caller's InvalidArgument.
FrameRecord RecordOf(const nlohmann::json& j) {
  FrameRecord r;
  r.timestamp_s = JsonDouble(j.at("timestamp_s"));
  r.has_pose = j.value("has_pose", false);
  if (j.contains("index")) r.index = JsonInt64(j.at("index"));
  if (j.contains("reference_index")) r.reference_index = JsonInt64(j.at("reference_index"));
  if (j.contains("pose_confidence")) r.pose_confidence = JsonDouble(j.at("pose_confidence"));
  if (j.contains("travel_distance_mm")) r.travel_distance_mm = JsonDouble(j.at("travel_distance_mm"));
  if (j.contains("distance_from_start_mm")) r.distance_from_start_mm = JsonDouble(j.at("distance_from_start_mm"));
  if (j.contains("ref_from_frame") && j.at("ref_from_frame").contains("m")) {
    const nlohmann::json& m = j.at("ref_from_frame").at("m");
    if (m.is_array() && m.size() == 16) {
      Eigen::Matrix4d t;
      for (int k = 0; k < 16; ++k) t(k / 4, k % 4) = JsonDouble(m.at(k));
      r.ref_from_frame = Eigen::Isometry3d(t);
    }
  }
  if (j.contains("lumen")) {
    const nlohmann::json& lumen = j.at("lumen");
    r.lumen_found = lumen.value("found", false);
    if (lumen.contains("centre_px")) {
      const nlohmann::json& c = lumen.at("centre_px");
      r.lumen_centre_px = Eigen::Vector2d(c.contains("x") ? JsonDouble(c.at("x")) : 0.0,
                                          c.contains("y") ? JsonDouble(c.at("y")) : 0.0);
    }
  }
  if (j.contains("timings")) {
    for (const nlohmann::json& t : j.at("timings")) {
      if (t.value("stage", std::string()) == kTotalStage) {
        r.total_ms = t.contains("ms") ? JsonDouble(t.at("ms")) : 0.0;
      }
    }
  }
  return r;
}

}  // namespace

absl::StatusOr<std::vector<FrameRecord>> ReadFramesJsonl(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open"));
  std::vector<FrameRecord> records;
  std::string line;
  int line_number = 0;
  while (std::getline(in, line)) {
    ++line_number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::string error;
    try {
      const nlohmann::json j = nlohmann::json::parse(line);
      if (j.is_object()) {
        records.push_back(RecordOf(j));
        continue;
      }
      error = "not a JSON object";
    } catch (const std::exception& e) {  // a parse error, a missing key, a value of another type
      error = e.what();
    }
    return absl::InvalidArgumentError(
        absl::StrCat(path, " line ", line_number, ": not a frame record: ", error));
  }
  return records;
}

}  // namespace haustra::eval
