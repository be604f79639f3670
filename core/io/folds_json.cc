#include "core/io/folds_json.h"

#include <optional>
#include <utility>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "core/common/geometry.h"
#include "core/io/files.h"

namespace haustra::io {
namespace {

using nlohmann::json;

// units, frame and scale of the top-level object.
absl::Status ReadHeader(const json& j, const std::string& path, FoldSet* set) {
  if (j.contains("units")) {
    if (!j["units"].is_string() || j["units"].get<std::string>() != "mm") {
      return absl::InvalidArgumentError(absl::StrCat(path, ": \"units\" must be \"mm\""));
    }
  }
  if (j.contains("frame")) {
    if (!j["frame"].is_string()) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": \"frame\" must be a string"));
    }
    set->frame = j["frame"].get<std::string>();
  }
  if (j.contains("scale")) {
    if (!j["scale"].is_string() || (j["scale"].get<std::string>() != "metric" &&
                                    j["scale"].get<std::string>() != "relative")) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": \"scale\" must be \"metric\" or \"relative\""));
    }
    set->scale = j["scale"].get<std::string>();
  }
  return absl::OkStatus();
}

// points_world: [[x, y, z], ...], finite. where = "<path>: folds[n]".
absl::StatusOr<Points3d> ReadPoints(const json& jf, const std::string& where) {
  if (!jf.contains("points_world") || !jf["points_world"].is_array()) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": missing array \"points_world\""));
  }
  Points3d points;
  int k = 0;
  for (const json& jp : jf["points_world"]) {
    if (!jp.is_array() || jp.size() != 3 || !jp[0].is_number() || !jp[1].is_number() ||
        !jp[2].is_number()) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": points_world[", k, "] must be [x, y, z]"));
    }
    const Eigen::Vector3d p(jp[0].get<double>(), jp[1].get<double>(), jp[2].get<double>());
    if (!p.allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": points_world[", k, "] is not finite"));
    }
    points.push_back(p);
    ++k;
  }
  return points;
}

// The optional keys of one fold: closed, circumference_mm, first_frame, last_frame,
// observations, confidence.
absl::Status ReadOptionalKeys(const json& jf, const std::string& where, FoldRing* fold) {
  std::optional<double> circumference_mm;
  if (jf.contains("circumference_mm")) {
    if (!jf["circumference_mm"].is_number()) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": \"circumference_mm\" must be a number"));
    }
    circumference_mm = jf["circumference_mm"].get<double>();
  }
  if (jf.contains("closed")) {
    if (!jf["closed"].is_boolean()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": \"closed\" must be true/false"));
    }
    fold->closed = jf["closed"].get<bool>();
  }
  fold->circumference_mm =
      circumference_mm.value_or(PolylineLength(fold->points_world_mm, fold->closed));
  for (const char* key : {"first_frame", "last_frame"}) {
    if (!jf.contains(key)) continue;
    if (!jf[key].is_number_integer()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": \"", key, "\" must be an integer"));
    }
    (std::string(key) == "first_frame" ? fold->first_frame : fold->last_frame) =
        jf[key].get<int64_t>();
  }
  if (jf.contains("observations")) {
    if (!jf["observations"].is_number_integer() || jf["observations"].get<int64_t>() < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": \"observations\" must be an integer >= 0"));
    }
    fold->observations = static_cast<int>(jf["observations"].get<int64_t>());
  }
  if (jf.contains("confidence")) {
    const bool ok = jf["confidence"].is_number() && jf["confidence"].get<double>() >= 0.0 &&
                    jf["confidence"].get<double>() <= 1.0;
    if (!ok) return absl::InvalidArgumentError(absl::StrCat(where, ": \"confidence\" must be in [0, 1]"));
    fold->confidence = jf["confidence"].get<double>();
  }
  return absl::OkStatus();
}

// folds[n]; its id defaults to n.
absl::StatusOr<FoldRing> ReadFold(const json& jf, const std::string& path, int n) {
  const std::string where = absl::StrCat(path, ": folds[", n, "]");
  if (!jf.is_object()) return absl::InvalidArgumentError(absl::StrCat(where, " is not an object"));
  FoldRing fold;
  fold.label = n;
  fold.closed = true;
  if (jf.contains("id")) {
    if (!jf["id"].is_number_integer()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": \"id\" must be an integer"));
    }
    fold.label = jf["id"].get<int>();
  }
  absl::StatusOr<Points3d> points = ReadPoints(jf, where);
  if (!points.ok()) return points.status();
  fold.points_world_mm = *std::move(points);
  if (absl::Status s = ReadOptionalKeys(jf, where, &fold); !s.ok()) return s;
  return fold;
}

}  // namespace

absl::StatusOr<FoldSet> ReadFoldsJson(const std::string& path) {
  absl::StatusOr<std::string> text = internal::ReadText(path);
  if (!text.ok()) return text.status();
  const json j = json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return absl::InvalidArgumentError(absl::StrCat(path, ": bad JSON"));
  if (!j.is_object()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": top level must be a JSON object"));
  }
  FoldSet set;
  if (absl::Status s = ReadHeader(j, path, &set); !s.ok()) return s;
  if (!j.contains("folds") || !j["folds"].is_array()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": missing array \"folds\""));
  }
  int n = 0;
  for (const json& jf : j["folds"]) {
    absl::StatusOr<FoldRing> fold = ReadFold(jf, path, n);
    if (!fold.ok()) return fold.status();
    set.folds.push_back(*std::move(fold));
    ++n;
  }
  return set;
}

absl::Status WriteFoldsJson(const std::string& path, const FoldSet& folds) {
  json j;
  j["units"] = "mm";
  j["frame"] = folds.frame;
  j["scale"] = folds.scale;
  j["folds"] = json::array();
  for (const FoldRing& f : folds.folds) {
    json jf;
    jf["id"] = f.label;
    jf["circumference_mm"] = f.circumference_mm;
    jf["closed"] = f.closed;
    if (f.first_frame >= 0) jf["first_frame"] = f.first_frame;
    if (f.last_frame >= 0) jf["last_frame"] = f.last_frame;
    if (f.observations > 0) jf["observations"] = f.observations;
    if (f.confidence >= 0.0) jf["confidence"] = f.confidence;
    json pts = json::array();
    for (const Eigen::Vector3d& p : f.points_world_mm) {
      if (!p.allFinite()) {
        return absl::InvalidArgumentError(
            absl::StrCat("fold ", f.label, " has a non-finite point; not writing ", path));
      }
      pts.push_back({p.x(), p.y(), p.z()});
    }
    jf["points_world"] = std::move(pts);
    j["folds"].push_back(std::move(jf));
  }
  return internal::WriteText(path, j.dump(1) + "\n");
}

}  // namespace haustra::io
