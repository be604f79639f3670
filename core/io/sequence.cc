#include "core/io/sequence.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <system_error>
#include <utility>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"

namespace haustra::io {
namespace {

namespace fs = std::filesystem;

std::string Join(const std::string& dir, const std::string& rel) {
  return (fs::path(dir) / rel).string();
}

bool IsFile(const std::string& path) {
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

bool IsDir(const std::string& path) {
  std::error_code ec;
  return fs::is_directory(path, ec);
}

std::string LowerExtension(const std::string& path) {
  return absl::AsciiStrToLower(fs::path(path).extension().string());
}

bool IsImageExtension(const std::string& ext) {
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg";
}

absl::Status EnsureDir(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !IsDir(dir)) {
    return absl::InternalError(absl::StrCat("cannot create folder ", dir, ": ", ec.message()));
  }
  return absl::OkStatus();
}

absl::Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return absl::InternalError(absl::StrCat("cannot open ", path, " for writing"));
  out << text;
  out.close();
  if (!out) return absl::InternalError(absl::StrCat("error while writing ", path));
  return absl::OkStatus();
}

absl::StatusOr<std::string> ReadText(const std::string& path) {
  if (!IsFile(path)) return absl::NotFoundError(absl::StrCat(path, ": file not found"));
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open for reading"));
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

absl::Status WithFile(const std::string& path, const absl::Status& status) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(path, ": ", status.message()));
}

absl::Status WriteImage(const std::string& path, const cv::Mat& image,
                        const std::vector<int>& params = {}) {
  try {
    if (!cv::imwrite(path, image, params)) {
      return absl::InternalError(absl::StrCat("cannot write image ", path));
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("cannot write image ", path, ": ", e.what()));
  }
  return absl::OkStatus();
}

// ---- cv::FileStorage helpers ---------------------------------------------------------------

absl::StatusOr<cv::FileStorage> OpenForRead(const std::string& path) {
  absl::StatusOr<std::string> text = ReadText(path);
  if (!text.ok()) return text.status();
  // OpenCV insists on its "%YAML:1.0" directive; plain YAML files (any YAML tool's output)
  // get it added, and a standard "%YAML 1.x" directive is replaced by it.
  if (absl::StartsWith(*text, "%YAML") && !absl::StartsWith(*text, "%YAML:1.")) {
    const size_t eol = text->find('\n');
    *text = text->substr(eol == std::string::npos ? text->size() : eol + 1);
  }
  if (!absl::StartsWith(*text, "%YAML")) {
    *text = absl::StrCat("%YAML:1.0\n", absl::StartsWith(*text, "---") ? "" : "---\n", *text);
  }
  try {
    cv::FileStorage fs(
        *text, cv::FileStorage::READ | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
    if (!fs.isOpened()) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": not a readable YAML file"));
    }
    return fs;
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": bad YAML: ", e.what()));
  }
}

// Reads a numeric node: a plain number, a sequence of numbers or an !!opencv-matrix.
absl::StatusOr<std::vector<double>> ReadNumbers(const cv::FileNode& node, const std::string& key) {
  std::vector<double> values;
  if (node.empty() || node.isNone()) {
    return absl::InvalidArgumentError(absl::StrCat("missing key \"", key, "\""));
  }
  if (node.isReal() || node.isInt()) {
    values.push_back(node.real());
  } else if (node.isSeq()) {
    for (const auto& child : node) {
      if (!child.isReal() && !child.isInt()) {
        return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" holds a non-number"));
      }
      values.push_back(child.real());
    }
  } else if (node.isMap()) {
    cv::Mat m;
    node >> m;
    if (m.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" is not a matrix"));
    }
    m.convertTo(m, CV_64F);
    m = m.reshape(1, 1);
    values.assign(m.ptr<double>(0), m.ptr<double>(0) + m.total());
  } else {
    return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" is not numeric"));
  }
  for (double v : values) {
    if (!std::isfinite(v)) {
      return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" holds a non-finite value"));
    }
  }
  return values;
}

absl::StatusOr<double> ReadNumber(const cv::FileNode& node, const std::string& key) {
  absl::StatusOr<std::vector<double>> v = ReadNumbers(node, key);
  if (!v.ok()) return v.status();
  if (v->size() != 1) {
    return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" must be one number"));
  }
  return v->front();
}

absl::StatusOr<int> ReadInt(const cv::FileNode& node, const std::string& key) {
  absl::StatusOr<double> v = ReadNumber(node, key);
  if (!v.ok()) return v.status();
  if (*v != std::floor(*v) || std::abs(*v) > 1e9) {
    return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" must be an integer"));
  }
  return static_cast<int>(*v);
}

absl::StatusOr<std::string> ReadString(const cv::FileNode& node, const std::string& key) {
  if (node.empty() || node.isNone()) {
    return absl::InvalidArgumentError(absl::StrCat("missing key \"", key, "\""));
  }
  if (!node.isString()) {
    return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" must be a string"));
  }
  return node.string();
}

// Runs a FileStorage write, turning cv::Exception into a Status that names the file.
template <typename Fn>
absl::Status WriteYaml(const std::string& path, Fn&& fn) {
  try {
    cv::FileStorage fs(path, cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML);
    if (!fs.isOpened())
      return absl::InternalError(absl::StrCat("cannot open ", path, " for writing"));
    fn(fs);
    fs.release();
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("cannot write ", path, ": ", e.what()));
  }
  return absl::OkStatus();
}

// ---- image helpers -------------------------------------------------------------------------

absl::StatusOr<cv::Mat> ReadMask(const std::string& path) {
  if (!IsFile(path)) return absl::NotFoundError(absl::StrCat("mask file ", path, " not found"));
  cv::Mat raw;
  try {
    raw = cv::imread(path, cv::IMREAD_UNCHANGED | cv::IMREAD_IGNORE_ORIENTATION);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("mask ", path, " unreadable: ", e.what()));
  }
  if (raw.empty()) return absl::InvalidArgumentError(absl::StrCat("mask ", path, " unreadable"));
  if (raw.depth() != CV_8U) {
    return absl::InvalidArgumentError(absl::StrCat("mask ", path, " must be 8-bit"));
  }
  cv::Mat gray;
  if (raw.channels() == 1) {
    gray = raw;
  } else if (raw.channels() == 3) {
    cv::cvtColor(raw, gray, cv::COLOR_BGR2GRAY);
  } else if (raw.channels() == 4) {
    cv::cvtColor(raw, gray, cv::COLOR_BGRA2GRAY);
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("mask ", path, " has ", raw.channels(), " channels"));
  }
  // Nonzero = valid; a lossy (JPEG) mask is thresholded at mid-gray instead.
  const std::string ext = LowerExtension(path);
  const double threshold = (ext == ".jpg" || ext == ".jpeg") ? 127.0 : 0.0;
  cv::Mat mask;
  cv::threshold(gray, mask, threshold, 255.0, cv::THRESH_BINARY);
  return mask;
}

// ---- text parsing --------------------------------------------------------------------------

bool ParseDouble(absl::string_view text, double* out) {
  return absl::SimpleAtod(absl::StripAsciiWhitespace(text), out) && std::isfinite(*out);
}

}  // namespace

// ============================================================================================
// camera.yaml

absl::StatusOr<Camera> ReadCameraYaml(const std::string& path) {
  absl::StatusOr<cv::FileStorage> fs_or = OpenForRead(path);
  if (!fs_or.ok()) return fs_or.status();
  cv::FileStorage& fs = *fs_or;
  try {
    absl::StatusOr<std::string> model_name = ReadString(fs["model"], "model");
    if (!model_name.ok()) return WithFile(path, model_name.status());
    absl::StatusOr<CameraModel> model = ParseCameraModel(*model_name);
    if (!model.ok()) return WithFile(path, model.status());
    const bool equidistant = *model_name == "equidistant";

    absl::StatusOr<int> width = ReadInt(fs["image_width"], "image_width");
    if (!width.ok()) return WithFile(path, width.status());
    absl::StatusOr<int> height = ReadInt(fs["image_height"], "image_height");
    if (!height.ok()) return WithFile(path, height.status());

    absl::StatusOr<std::vector<double>> k = ReadNumbers(fs["K"], "K");
    if (!k.ok()) return WithFile(path, k.status());
    if (k->size() != 9) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": K must be a 3x3 matrix, got ", k->size(), " values"));
    }
    const std::vector<double>& kk = *k;
    if (kk[1] != 0.0 || kk[3] != 0.0 || kk[6] != 0.0 || kk[7] != 0.0 || kk[8] != 1.0) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": K must be [fx 0 cx; 0 fy cy; 0 0 1] (no skew), got other entries"));
    }

    std::vector<double> d;
    const cv::FileNode d_node = fs["D"];
    if (d_node.empty() || d_node.isNone()) {
      if (!equidistant) {
        return absl::InvalidArgumentError(absl::StrCat(path, ": missing key \"D\""));
      }
      d.assign(4, 0.0);
    } else {
      absl::StatusOr<std::vector<double>> dv = ReadNumbers(d_node, "D");
      if (!dv.ok()) return WithFile(path, dv.status());
      d = *dv;
      if (*model == CameraModel::kKannalaBrandt && d.size() != 4) {
        return absl::InvalidArgumentError(
            absl::StrCat(path, ": ", *model_name, " needs D with 4 values k1..k4, got ", d.size()));
      }
      if (*model == CameraModel::kPinhole && d.size() != 4 && d.size() != 5) {
        return absl::InvalidArgumentError(absl::StrCat(
            path, ": pinhole needs D with 4 or 5 values k1 k2 p1 p2 [k3], got ", d.size()));
      }
      if (equidistant && std::any_of(d.begin(), d.end(), [](double x) { return x != 0.0; })) {
        return absl::InvalidArgumentError(
            absl::StrCat(path, ": model \"equidistant\" requires D = 0"));
      }
    }

    double fov_deg = 0.0;
    const cv::FileNode fov_node = fs["fov_deg"];
    if (!fov_node.empty() && !fov_node.isNone()) {
      absl::StatusOr<double> fov = ReadNumber(fov_node, "fov_deg");
      if (!fov.ok()) return WithFile(path, fov.status());
      if (!(*fov > 0.0 && *fov <= 360.0)) {
        return absl::InvalidArgumentError(
            absl::StrCat(path, ": fov_deg must be in (0, 360], got ", *fov));
      }
      fov_deg = *fov;
    }

    cv::Mat mask;
    const cv::FileNode mask_node = fs["mask"];
    if (!mask_node.empty() && !mask_node.isNone()) {
      absl::StatusOr<std::string> mask_file = ReadString(mask_node, "mask");
      if (!mask_file.ok()) return WithFile(path, mask_file.status());
      if (!mask_file->empty()) {
        const fs::path rel(*mask_file);
        const std::string mask_path =
            rel.is_absolute() ? rel.string() : (fs::path(path).parent_path() / rel).string();
        absl::StatusOr<cv::Mat> m = ReadMask(mask_path);
        if (!m.ok()) return WithFile(path, m.status());
        if (m->cols != *width || m->rows != *height) {
          return absl::InvalidArgumentError(
              absl::StrCat(path, ": mask ", mask_path, " is ", m->cols, " x ", m->rows,
                           " but the image is ", *width, " x ", *height));
        }
        mask = *m;
      }
    }

    absl::StatusOr<Camera> camera =
        Camera::Create(*model, *width, *height, kk[0], kk[4], kk[2], kk[5], d, fov_deg, mask);
    if (!camera.ok()) return WithFile(path, camera.status());
    return camera;
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": bad camera YAML: ", e.what()));
  }
}

absl::Status WriteCameraYaml(const std::string& path, const Camera& camera,
                             const std::string& mask_file) {
  std::string mask_rel = mask_file;
  if (!camera.mask().empty() && mask_rel.empty()) mask_rel = "mask.png";
  if (!camera.mask().empty()) {
    const std::string mask_path = (fs::path(path).parent_path() / mask_rel).string();
    absl::Status st = WriteImage(mask_path, camera.mask());
    if (!st.ok()) return st;
  }
  const cv::Matx33d k = camera.K();
  std::vector<double> d = camera.distortion();
  // Pinhole cameras are stored with 4 coefficients when k3 = 0 (the common form).
  if (camera.model() == CameraModel::kPinhole && d.size() == 5 && d[4] == 0.0) d.resize(4);
  const cv::Mat d_mat = cv::Mat(d, true).reshape(1, static_cast<int>(d.size()));
  return WriteYaml(path, [&](cv::FileStorage& fs) {
    fs << "model" << CameraModelName(camera.model());
    fs << "image_width" << camera.width_px();
    fs << "image_height" << camera.height_px();
    fs << "K" << cv::Mat(k);
    fs << "D" << d_mat;
    if (camera.has_explicit_fov()) fs << "fov_deg" << camera.fov_deg();
    if (!camera.mask().empty()) fs << "mask" << mask_rel;
  });
}

// ============================================================================================
// light.yaml

absl::StatusOr<LightCalibration> ReadLightYaml(const std::string& path) {
  absl::StatusOr<cv::FileStorage> fs_or = OpenForRead(path);
  if (!fs_or.ok()) return fs_or.status();
  cv::FileStorage& fs = *fs_or;
  try {
    LightCalibration light;
    light.known = true;
    absl::StatusOr<double> c = ReadNumber(fs["C"], "C");
    if (!c.ok()) return WithFile(path, c.status());
    if (!(*c > 0.0)) return absl::InvalidArgumentError(absl::StrCat(path, ": C must be > 0"));
    light.c = *c;
    if (!fs["gamma"].empty() && !fs["gamma"].isNone()) {
      absl::StatusOr<double> g = ReadNumber(fs["gamma"], "gamma");
      if (!g.ok()) return WithFile(path, g.status());
      if (!(*g > 0.0)) return absl::InvalidArgumentError(absl::StrCat(path, ": gamma must be > 0"));
      light.gamma = *g;
    }
    if (!fs["light_offset_mm"].empty() && !fs["light_offset_mm"].isNone()) {
      absl::StatusOr<std::vector<double>> o = ReadNumbers(fs["light_offset_mm"], "light_offset_mm");
      if (!o.ok()) return WithFile(path, o.status());
      if (o->size() != 3) {
        return absl::InvalidArgumentError(
            absl::StrCat(path, ": light_offset_mm must hold 3 numbers, got ", o->size()));
      }
      light.light_offset_mm = Eigen::Vector3d((*o)[0], (*o)[1], (*o)[2]);
    }
    if (!fs["albedo"].empty() && !fs["albedo"].isNone()) {
      absl::StatusOr<double> a = ReadNumber(fs["albedo"], "albedo");
      if (!a.ok()) return WithFile(path, a.status());
      if (!(*a > 0.0))
        return absl::InvalidArgumentError(absl::StrCat(path, ": albedo must be > 0"));
      light.albedo = *a;
    }
    return light;
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": bad light YAML: ", e.what()));
  }
}

absl::Status WriteLightYaml(const std::string& path, const LightCalibration& light) {
  if (!(light.c > 0.0) || !(light.gamma > 0.0) || !(light.albedo > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("light calibration for ", path, " needs C, gamma and albedo > 0"));
  }
  return WriteYaml(path, [&](cv::FileStorage& fs) {
    fs << "C" << light.c;
    fs << "gamma" << light.gamma;
    fs << "light_offset_mm"
       << "[" << light.light_offset_mm.x() << light.light_offset_mm.y() << light.light_offset_mm.z()
       << "]";
    fs << "albedo" << light.albedo;
  });
}

// ============================================================================================
// TUM trajectories

absl::StatusOr<std::vector<PoseStamped>> ReadTum(const std::string& path) {
  absl::StatusOr<std::string> text = ReadText(path);
  if (!text.ok()) return text.status();
  std::vector<PoseStamped> poses;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(*text, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || line.front() == '#') continue;
    std::vector<absl::string_view> fields =
        absl::StrSplit(line, absl::ByAnyChar(" \t,"), absl::SkipEmpty());
    if (fields.size() != 8) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, " line ", line_number,
          ": expected 8 values \"timestamp tx ty tz qx qy qz qw\", got ", fields.size()));
    }
    double v[8];
    for (int i = 0; i < 8; ++i) {
      if (!ParseDouble(fields[i], &v[i])) {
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
    poses.push_back(pose);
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
  return WriteText(path, out);
}

// ============================================================================================
// folds.json

absl::StatusOr<FoldSet> ReadFoldsJson(const std::string& path) {
  absl::StatusOr<std::string> text = ReadText(path);
  if (!text.ok()) return text.status();
  const nlohmann::json j = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return absl::InvalidArgumentError(absl::StrCat(path, ": bad JSON"));
  if (!j.is_object()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": top level must be a JSON object"));
  }
  FoldSet set;
  if (j.contains("units")) {
    if (!j["units"].is_string() || j["units"].get<std::string>() != "mm") {
      return absl::InvalidArgumentError(absl::StrCat(path, ": \"units\" must be \"mm\""));
    }
  }
  if (j.contains("frame")) {
    if (!j["frame"].is_string()) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": \"frame\" must be a string"));
    }
    set.frame = j["frame"].get<std::string>();
  }
  if (j.contains("scale")) {
    if (!j["scale"].is_string() || (j["scale"].get<std::string>() != "metric" &&
                                    j["scale"].get<std::string>() != "relative")) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": \"scale\" must be \"metric\" or \"relative\""));
    }
    set.scale = j["scale"].get<std::string>();
  }
  if (!j.contains("folds") || !j["folds"].is_array()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": missing array \"folds\""));
  }
  int n = 0;
  for (const nlohmann::json& jf : j["folds"]) {
    const std::string where = absl::StrCat(path, ": folds[", n, "]");
    if (!jf.is_object())
      return absl::InvalidArgumentError(absl::StrCat(where, " is not an object"));
    Fold fold;
    fold.id = n;
    if (jf.contains("id")) {
      if (!jf["id"].is_number_integer()) {
        return absl::InvalidArgumentError(absl::StrCat(where, ": \"id\" must be an integer"));
      }
      fold.id = jf["id"].get<int>();
    }
    if (!jf.contains("points_world") || !jf["points_world"].is_array()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": missing array \"points_world\""));
    }
    int k = 0;
    for (const nlohmann::json& jp : jf["points_world"]) {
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
      fold.points_world_mm.push_back(p);
      ++k;
    }
    if (jf.contains("circumference_mm")) {
      if (!jf["circumference_mm"].is_number()) {
        return absl::InvalidArgumentError(
            absl::StrCat(where, ": \"circumference_mm\" must be a number"));
      }
      fold.circumference_mm = jf["circumference_mm"].get<double>();
    }
    if (jf.contains("closed")) {
      if (!jf["closed"].is_boolean()) {
        return absl::InvalidArgumentError(absl::StrCat(where, ": \"closed\" must be true/false"));
      }
      fold.closed = jf["closed"].get<bool>();
    }
    for (const char* key : {"first_frame", "last_frame"}) {
      if (!jf.contains(key)) continue;
      if (!jf[key].is_number_integer()) {
        return absl::InvalidArgumentError(
            absl::StrCat(where, ": \"", key, "\" must be an integer"));
      }
      (std::string(key) == "first_frame" ? fold.first_frame : fold.last_frame) = jf[key].get<int>();
    }
    set.folds.push_back(std::move(fold));
    ++n;
  }
  return set;
}

absl::Status WriteFoldsJson(const std::string& path, const FoldSet& folds) {
  nlohmann::json j;
  j["units"] = "mm";
  j["frame"] = folds.frame;
  j["scale"] = folds.scale;
  j["folds"] = nlohmann::json::array();
  for (const Fold& f : folds.folds) {
    nlohmann::json jf;
    jf["id"] = f.id;
    jf["circumference_mm"] =
        f.circumference_mm.value_or(PolylineLength(f.points_world_mm, f.closed));
    jf["closed"] = f.closed;
    if (f.first_frame) jf["first_frame"] = *f.first_frame;
    if (f.last_frame) jf["last_frame"] = *f.last_frame;
    nlohmann::json pts = nlohmann::json::array();
    for (const Eigen::Vector3d& p : f.points_world_mm) {
      if (!p.allFinite()) {
        return absl::InvalidArgumentError(
            absl::StrCat("fold ", f.id, " has a non-finite point; not writing ", path));
      }
      pts.push_back({p.x(), p.y(), p.z()});
    }
    jf["points_world"] = std::move(pts);
    j["folds"].push_back(std::move(jf));
  }
  return WriteText(path, j.dump(1) + "\n");
}

// ============================================================================================
// Whole sequences

namespace {

absl::StatusOr<SequenceInfo> ReadSequenceYaml(const std::string& path) {
  absl::StatusOr<cv::FileStorage> fs_or = OpenForRead(path);
  if (!fs_or.ok()) return fs_or.status();
  cv::FileStorage& fs = *fs_or;
  SequenceInfo info;
  try {
    for (auto [key, field] : {std::pair<const char*, std::string*>{"name", &info.name},
                              {"source", &info.source},
                              {"notes", &info.notes}}) {
      const cv::FileNode node = fs[key];
      if (node.empty() || node.isNone()) continue;
      if (node.isString()) {
        *field = node.string();
      } else if (node.isInt()) {
        *field = std::to_string(static_cast<int>(node));
      } else if (node.isReal()) {
        *field = absl::StrCat(node.real());
      } else {
        return absl::InvalidArgumentError(absl::StrCat(path, ": \"", key, "\" must be a string"));
      }
    }
    const cv::FileNode fps = fs["fps"];
    if (!fps.empty() && !fps.isNone()) {
      absl::StatusOr<double> v = ReadNumber(fps, "fps");
      if (!v.ok()) return WithFile(path, v.status());
      if (!(*v > 0.0)) {
        return absl::InvalidArgumentError(absl::StrCat(path, ": fps must be > 0, got ", *v));
      }
      info.fps = *v;
    }
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": bad YAML: ", e.what()));
  }
  return info;
}

struct CsvRow {
  int index = 0;
  double timestamp_s = 0.0;
  std::string file;
};

// frames.csv: "index,timestamp_s,file" with a header line (columns found by name; a file
// without a header is read in that order).
absl::StatusOr<std::vector<CsvRow>> ReadFramesCsv(const std::string& path) {
  absl::StatusOr<std::string> text = ReadText(path);
  if (!text.ok()) return text.status();
  std::vector<CsvRow> rows;
  int col_index = 0, col_time = 1, col_file = 2;
  int line_number = 0;
  bool first = true;
  for (absl::string_view line : absl::StrSplit(*text, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || line.front() == '#') continue;
    std::vector<std::string> f = absl::StrSplit(line, ',');
    for (std::string& s : f) s = std::string(absl::StripAsciiWhitespace(s));
    if (first) {
      first = false;
      double dummy;
      if (f.empty() || !ParseDouble(f[0], &dummy)) {  // header line
        col_index = col_time = col_file = -1;
        for (int i = 0; i < static_cast<int>(f.size()); ++i) {
          const std::string name = absl::AsciiStrToLower(f[i]);
          if (name == "index") col_index = i;
          if (name == "timestamp_s") col_time = i;
          if (name == "file") col_file = i;
        }
        if (col_time < 0) {
          return absl::InvalidArgumentError(
              absl::StrCat(path, " line ", line_number, ": header lacks \"timestamp_s\""));
        }
        continue;
      }
    }
    const int needed = std::max({col_index, col_time, col_file}) + 1;
    if (static_cast<int>(f.size()) < needed) {
      return absl::InvalidArgumentError(absl::StrCat(path, " line ", line_number, ": expected ",
                                                     needed, " comma-separated fields, got ",
                                                     f.size()));
    }
    CsvRow row;
    row.index = static_cast<int>(rows.size());
    if (col_index >= 0) {
      if (!absl::SimpleAtoi(f[col_index], &row.index)) {
        return absl::InvalidArgumentError(
            absl::StrCat(path, " line ", line_number, ": bad index \"", f[col_index], "\""));
      }
    }
    if (!ParseDouble(f[col_time], &row.timestamp_s)) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, " line ", line_number, ": bad timestamp \"", f[col_time], "\""));
    }
    if (col_file >= 0) row.file = f[col_file];
    rows.push_back(std::move(row));
  }
  return rows;
}

std::string FrameStem(const FrameEntry& frame) { return fs::path(frame.file).stem().string(); }

}  // namespace

absl::StatusOr<Sequence> ReadSequence(const std::string& dir) {
  if (!IsDir(dir)) return absl::NotFoundError(absl::StrCat("sequence folder ", dir, " not found"));
  Sequence seq;
  seq.dir = dir;

  const std::string camera_path = Join(dir, "camera.yaml");
  if (!IsFile(camera_path)) {
    return absl::NotFoundError(absl::StrCat(camera_path, ": required camera.yaml is missing"));
  }
  absl::StatusOr<Camera> camera = ReadCameraYaml(camera_path);
  if (!camera.ok()) return camera.status();
  seq.camera = *std::move(camera);

  const std::string info_path = Join(dir, "sequence.yaml");
  if (IsFile(info_path)) {
    absl::StatusOr<SequenceInfo> info = ReadSequenceYaml(info_path);
    if (!info.ok()) return info.status();
    seq.info = *std::move(info);
  }
  if (seq.info.name.empty()) seq.info.name = fs::path(dir).lexically_normal().filename().string();
  if (seq.info.name.empty()) {
    seq.info.name = fs::path(dir).lexically_normal().parent_path().filename().string();
  }

  // frames/: every image file, in file name order.
  const std::string frames_dir = Join(dir, "frames");
  if (!IsDir(frames_dir)) {
    return absl::NotFoundError(absl::StrCat(frames_dir, ": required frames/ folder is missing"));
  }
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(frames_dir, ec)) {
    if (!e.is_regular_file()) continue;
    const std::string name = e.path().filename().string();
    if (IsImageExtension(LowerExtension(name))) names.push_back(name);
  }
  if (ec) return absl::InternalError(absl::StrCat(frames_dir, ": cannot list: ", ec.message()));
  if (names.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(frames_dir, ": no frames (.png, .jpg or .jpeg) in the folder"));
  }
  std::sort(names.begin(), names.end());
  for (int i = 0; i < static_cast<int>(names.size()); ++i) {
    FrameEntry entry;
    entry.index = i;
    entry.timestamp_s = i / seq.info.fps;
    entry.file = "frames/" + names[i];
    seq.frames.push_back(std::move(entry));
  }

  const std::string csv_path = Join(dir, "frames.csv");
  if (IsFile(csv_path)) {
    absl::StatusOr<std::vector<CsvRow>> rows = ReadFramesCsv(csv_path);
    if (!rows.ok()) return rows.status();
    if (rows->size() != seq.frames.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          csv_path, ": lists ", rows->size(), " frames but frames/ holds ", seq.frames.size()));
    }
    std::sort(rows->begin(), rows->end(),
              [](const CsvRow& a, const CsvRow& b) { return a.index < b.index; });
    for (size_t i = 0; i < rows->size(); ++i) {
      const CsvRow& row = (*rows)[i];
      if (row.index != static_cast<int>(i)) {
        return absl::InvalidArgumentError(
            absl::StrCat(csv_path, ": indices must be 0..", rows->size() - 1, " once each (index ",
                         row.index, " found where ", i, " expected)"));
      }
      if (!row.file.empty() &&
          fs::path(row.file).filename().string() != fs::path(seq.frames[i].file).filename()) {
        return absl::InvalidArgumentError(absl::StrCat(csv_path, ": frame ", i, " is \"", row.file,
                                                       "\" but in file name order it is \"",
                                                       seq.frames[i].file, "\""));
      }
      if (i > 0 && !(row.timestamp_s > (*rows)[i - 1].timestamp_s)) {
        return absl::InvalidArgumentError(absl::StrCat(csv_path, ": timestamp of frame ", i, " (",
                                                       row.timestamp_s, ") does not increase"));
      }
      seq.frames[i].timestamp_s = row.timestamp_s;
    }
  }

  const std::string light_path = Join(dir, "light.yaml");
  if (IsFile(light_path)) {
    absl::StatusOr<LightCalibration> light = ReadLightYaml(light_path);
    if (!light.ok()) return light.status();
    seq.light = *light;
  }

  const std::string poses_path = Join(dir, "gt/poses.txt");
  if (IsFile(poses_path)) {
    absl::StatusOr<std::vector<PoseStamped>> poses = ReadTum(poses_path);
    if (!poses.ok()) return poses.status();
    if (poses->size() != seq.frames.size()) {
      return absl::InvalidArgumentError(absl::StrCat(poses_path, ": holds ", poses->size(),
                                                     " poses but the sequence has ",
                                                     seq.frames.size(), " frames"));
    }
    seq.gt_poses = *std::move(poses);
  }

  const std::string folds_path = Join(dir, "gt/folds.json");
  if (IsFile(folds_path)) {
    absl::StatusOr<FoldSet> folds = ReadFoldsJson(folds_path);
    if (!folds.ok()) return folds.status();
    seq.gt_folds = *std::move(folds);
  }

  const std::string depth_dir = Join(dir, "gt/depth");
  if (IsDir(depth_dir)) {
    for (const auto& e : fs::directory_iterator(depth_dir, ec)) {
      if (e.is_regular_file() && LowerExtension(e.path().string()) == ".png") {
        seq.has_gt_depth = true;
        break;
      }
    }
  }
  return seq;
}

absl::StatusOr<cv::Mat> ReadFrame(const Sequence& seq, int index) {
  if (index < 0 || index >= static_cast<int>(seq.frames.size())) {
    return absl::OutOfRangeError(absl::StrCat("frame ", index, " out of range: ", seq.dir, " has ",
                                              seq.frames.size(), " frames"));
  }
  const std::string path = Join(seq.dir, seq.frames[index].file);
  if (!IsFile(path)) return absl::NotFoundError(absl::StrCat(path, ": frame file not found"));
  cv::Mat image;
  try {
    image = cv::imread(path, cv::IMREAD_UNCHANGED | cv::IMREAD_IGNORE_ORIENTATION);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": unreadable frame: ", e.what()));
  }
  if (image.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": unreadable frame (not a valid image)"));
  }
  if (image.depth() != CV_8U) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": frames must be 8-bit, this one is ",
                     image.depth() == CV_16U ? "16-bit" : "not 8-bit"));
  }
  if (image.channels() == 4) {
    cv::cvtColor(image, image, cv::COLOR_BGRA2BGR);
  } else if (image.channels() != 1 && image.channels() != 3) {
    return absl::InvalidArgumentError(absl::StrCat(
        path, ": frames must be gray or BGR, this one has ", image.channels(), " channels"));
  }
  if (image.cols != seq.camera.width_px() || image.rows != seq.camera.height_px()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": frame is ", image.cols, " x ", image.rows, " but camera.yaml says ",
                     seq.camera.width_px(), " x ", seq.camera.height_px()));
  }
  return image;
}

absl::StatusOr<cv::Mat> ReadGtDepth(const Sequence& seq, int index) {
  if (index < 0 || index >= static_cast<int>(seq.frames.size())) {
    return absl::OutOfRangeError(absl::StrCat("depth of frame ", index, " out of range: ", seq.dir,
                                              " has ", seq.frames.size(), " frames"));
  }
  std::string path = Join(seq.dir, absl::StrCat("gt/depth/", FrameStem(seq.frames[index]), ".png"));
  if (!IsFile(path)) path = Join(seq.dir, absl::StrFormat("gt/depth/%06d.png", index));
  if (!IsFile(path)) {
    return absl::NotFoundError(absl::StrCat(path, ": no ground-truth depth for frame ", index));
  }
  cv::Mat raw;
  try {
    raw = cv::imread(path, cv::IMREAD_UNCHANGED | cv::IMREAD_IGNORE_ORIENTATION);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": unreadable depth: ", e.what()));
  }
  if (raw.empty()) return absl::InvalidArgumentError(absl::StrCat(path, ": unreadable depth"));
  if (raw.type() != CV_16UC1) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": depth must be a 16-bit single-channel PNG"));
  }
  if (raw.cols != seq.camera.width_px() || raw.rows != seq.camera.height_px()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": depth is ", raw.cols, " x ", raw.rows,
                                                   " but the camera is ", seq.camera.width_px(),
                                                   " x ", seq.camera.height_px()));
  }
  cv::Mat depth_mm;
  raw.convertTo(depth_mm, CV_32F, 0.01);
  return depth_mm;
}

// ============================================================================================
// SequenceWriter

absl::Status SequenceWriter::Options::Validate() const {
  if (frame_extension != ".png" && frame_extension != ".jpg") {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter: frame_extension must be \".png\" or \".jpg\", got \"",
                     frame_extension, "\""));
  }
  if (jpeg_quality < 0 || jpeg_quality > 100) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter: jpeg_quality must be in 0..100, got ", jpeg_quality));
  }
  return absl::OkStatus();
}

absl::StatusOr<SequenceWriter> SequenceWriter::Create(const std::string& dir, const Camera& camera,
                                                      const SequenceInfo& info,
                                                      const Options& options) {
  if (absl::Status st = options.Validate(); !st.ok()) return st;
  if (!(info.fps > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter for ", dir, ": fps must be > 0"));
  }
  if (camera.width_px() <= 0 || camera.height_px() <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter for ", dir, ": camera has no image size"));
  }
  const std::string frames_dir = Join(dir, "frames");
  if (IsDir(frames_dir)) {
    std::error_code ec;
    if (!fs::is_empty(frames_dir, ec)) {
      return absl::AlreadyExistsError(
          absl::StrCat(frames_dir, " already holds files; write into an empty folder"));
    }
  }
  if (absl::Status st = EnsureDir(frames_dir); !st.ok()) return st;
  if (absl::Status st = WriteCameraYaml(Join(dir, "camera.yaml"), camera, "mask.png"); !st.ok()) {
    return st;
  }
  SequenceWriter w;
  w.dir_ = dir;
  w.options_ = options;
  w.info_ = info;
  w.camera_ = camera;
  return w;
}

absl::Status SequenceWriter::AddFrame(const cv::Mat& image, double timestamp_s,
                                      const std::optional<Eigen::Isometry3d>& world_from_cam,
                                      const cv::Mat& depth_mm) {
  const int index = static_cast<int>(frames_.size());
  if (image.type() != CV_8UC1 && image.type() != CV_8UC3) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter frame ", index, ": image must be 8-bit gray or BGR"));
  }
  if (image.cols != camera_.width_px() || image.rows != camera_.height_px()) {
    return absl::InvalidArgumentError(
        absl::StrCat("SequenceWriter frame ", index, ": image is ", image.cols, " x ", image.rows,
                     " but the camera is ", camera_.width_px(), " x ", camera_.height_px()));
  }
  if (!std::isfinite(timestamp_s) ||
      (!frames_.empty() && !(timestamp_s > frames_.back().timestamp_s))) {
    return absl::InvalidArgumentError(absl::StrCat("SequenceWriter frame ", index, ": timestamp ",
                                                   timestamp_s, " must increase"));
  }
  if (index > 0 && world_from_cam.has_value() != any_pose_) {
    return absl::InvalidArgumentError(absl::StrCat("SequenceWriter frame ", index,
                                                   ": give a GT pose for every frame or for none"));
  }
  if (!depth_mm.empty()) {
    if (depth_mm.type() != CV_32FC1 || depth_mm.cols != image.cols || depth_mm.rows != image.rows) {
      return absl::InvalidArgumentError(absl::StrCat(
          "SequenceWriter frame ", index, ": depth must be CV_32F mm of the image's size"));
    }
  }

  FrameEntry entry;
  entry.index = index;
  entry.timestamp_s = timestamp_s;
  entry.file = absl::StrFormat("frames/%06d%s", index, options_.frame_extension);
  std::vector<int> params;
  if (options_.frame_extension == ".jpg")
    params = {cv::IMWRITE_JPEG_QUALITY, options_.jpeg_quality};
  if (absl::Status st = WriteImage(Join(dir_, entry.file), image, params); !st.ok()) return st;

  if (!depth_mm.empty()) {
    const std::string depth_dir = Join(dir_, "gt/depth");
    if (absl::Status st = EnsureDir(depth_dir); !st.ok()) return st;
    cv::Mat d16(depth_mm.size(), CV_16UC1);
    for (int v = 0; v < depth_mm.rows; ++v) {
      const float* src = depth_mm.ptr<float>(v);
      uint16_t* dst = d16.ptr<uint16_t>(v);
      for (int u = 0; u < depth_mm.cols; ++u) {
        const double cm100 = std::isfinite(src[u]) && src[u] > 0 ? std::round(src[u] * 100.0) : 0.0;
        dst[u] = static_cast<uint16_t>(std::min(cm100, 65535.0));
      }
    }
    if (absl::Status st = WriteImage(Join(depth_dir, absl::StrFormat("%06d.png", index)), d16);
        !st.ok()) {
      return st;
    }
  }

  if (world_from_cam.has_value()) {
    any_pose_ = true;
    poses_.push_back(PoseStamped{timestamp_s, *world_from_cam});
  }
  frames_.push_back(std::move(entry));
  return absl::OkStatus();
}

absl::Status SequenceWriter::SetLight(const LightCalibration& light) {
  return WriteLightYaml(Join(dir_, "light.yaml"), light);
}

absl::Status SequenceWriter::SetGtFolds(const FoldSet& folds) {
  if (absl::Status st = EnsureDir(Join(dir_, "gt")); !st.ok()) return st;
  return WriteFoldsJson(Join(dir_, "gt/folds.json"), folds);
}

absl::Status SequenceWriter::Finish() {
  if (frames_.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("SequenceWriter for ", dir_, ": no frames were added"));
  }
  std::string csv = "index,timestamp_s,file\n";
  for (const FrameEntry& f : frames_) {
    absl::StrAppend(&csv, f.index, ",", absl::StrFormat("%.9f", f.timestamp_s), ",", f.file, "\n");
  }
  if (absl::Status st = WriteText(Join(dir_, "frames.csv"), csv); !st.ok()) return st;

  absl::Status st = WriteYaml(Join(dir_, "sequence.yaml"), [&](cv::FileStorage& fs) {
    if (!info_.name.empty()) fs << "name" << info_.name;
    fs << "fps" << info_.fps;
    if (!info_.source.empty()) fs << "source" << info_.source;
    if (!info_.notes.empty()) fs << "notes" << info_.notes;
  });
  if (!st.ok()) return st;

  if (any_pose_) {
    if (absl::Status s = EnsureDir(Join(dir_, "gt")); !s.ok()) return s;
    return WriteTum(Join(dir_, "gt/poses.txt"), poses_,
                    {"timestamp tx ty tz qx qy qz qw  (world_from_cam, OpenCV camera axes, mm)"});
  }
  return absl::OkStatus();
}

}  // namespace haustra::io
