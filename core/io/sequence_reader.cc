#include "core/io/sequence_reader.h"

#include <algorithm>
#include <filesystem>
#include <system_error>
#include <utility>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/io/camera_yaml.h"
#include "core/io/files.h"
#include "core/io/folds_json.h"
#include "core/io/light_yaml.h"
#include "core/io/lumen_csv.h"
#include "core/io/tum.h"

namespace haustra::io {
namespace {

namespace fs = std::filesystem;
using internal::IsDir;
using internal::IsFile;
using internal::Join;
using internal::WithFile;

// ---- sequence.yaml -------------------------------------------------------------------------

absl::StatusOr<SequenceInfo> ReadSequenceYamlNodes(const cv::FileStorage& yaml,
                                                   const std::string& path) {
  SequenceInfo info;
  for (auto [key, field] : {std::pair<const char*, std::string*>{"name", &info.name},
                            {"source", &info.source},
                            {"notes", &info.notes}}) {
    const cv::FileNode node = yaml[key];
    if (!internal::HasValue(node)) continue;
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
  const cv::FileNode fps = yaml["fps"];
  if (internal::HasValue(fps)) {
    absl::StatusOr<double> v = internal::ReadNumber(fps, "fps");
    if (!v.ok()) return WithFile(path, v.status());
    if (!(*v > 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": fps must be > 0, got ", *v));
    }
    info.fps = *v;
  }
  return info;
}

absl::StatusOr<SequenceInfo> ReadSequenceYaml(const std::string& path) {
  return internal::ReadYaml<SequenceInfo>(
      path, "YAML", [&](const cv::FileStorage& yaml) { return ReadSequenceYamlNodes(yaml, path); });
}

// ---- frames.csv ----------------------------------------------------------------------------

struct CsvRow {
  int index = 0;
  double timestamp_s = 0.0;
  std::string file;
};

// Column positions; -1 = absent. Without a header line: index, timestamp_s, file.
struct CsvColumns {
  int index = 0, time = 1, file = 2;
};

// A header line names the columns; it must have "timestamp_s".
absl::StatusOr<CsvColumns> ParseCsvHeader(const std::vector<std::string>& fields,
                                          const std::string& path, int line_number) {
  CsvColumns cols{-1, -1, -1};
  for (int i = 0; i < static_cast<int>(fields.size()); ++i) {
    const std::string name = absl::AsciiStrToLower(fields[i]);
    if (name == "index") cols.index = i;
    if (name == "timestamp_s") cols.time = i;
    if (name == "file") cols.file = i;
  }
  if (cols.time < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, " line ", line_number, ": header lacks \"timestamp_s\""));
  }
  return cols;
}

absl::StatusOr<CsvRow> ParseCsvRow(const std::vector<std::string>& f, const CsvColumns& cols,
                                   int default_index, const std::string& path, int line_number) {
  const int needed = std::max({cols.index, cols.time, cols.file}) + 1;
  if (static_cast<int>(f.size()) < needed) {
    return absl::InvalidArgumentError(absl::StrCat(path, " line ", line_number, ": expected ",
                                                   needed, " comma-separated fields, got ",
                                                   f.size()));
  }
  CsvRow row;
  row.index = default_index;
  if (cols.index >= 0 && !absl::SimpleAtoi(f[cols.index], &row.index)) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, " line ", line_number, ": bad index \"", f[cols.index], "\""));
  }
  if (!internal::ParseDouble(f[cols.time], &row.timestamp_s)) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, " line ", line_number, ": bad timestamp \"", f[cols.time], "\""));
  }
  if (cols.file >= 0) row.file = f[cols.file];
  return row;
}

// frames.csv: "index,timestamp_s,file" with a header line (columns found by name; a file
// without a header is read in that order).
absl::StatusOr<std::vector<CsvRow>> ReadFramesCsv(const std::string& path) {
  absl::StatusOr<std::vector<internal::CsvLine>> lines = internal::ReadCsvLines(path);
  if (!lines.ok()) return lines.status();
  std::vector<CsvRow> rows;
  CsvColumns cols;
  bool first = true;
  for (const auto& [line_number, f] : *lines) {
    if (first) {
      first = false;
      double number;
      if (f.empty() || !internal::ParseDouble(f[0], &number)) {  // header line
        absl::StatusOr<CsvColumns> header = ParseCsvHeader(f, path, line_number);
        if (!header.ok()) return header.status();
        cols = *header;
        continue;
      }
    }
    absl::StatusOr<CsvRow> row =
        ParseCsvRow(f, cols, static_cast<int>(rows.size()), path, line_number);
    if (!row.ok()) return row.status();
    rows.push_back(*std::move(row));
  }
  return rows;
}

// Timestamps from frames.csv, which must list the frames of frames/ once each, in file name
// order, with increasing timestamps.
absl::Status ApplyFramesCsv(const std::string& csv_path, std::vector<FrameEntry>* frames) {
  absl::StatusOr<std::vector<CsvRow>> rows = ReadFramesCsv(csv_path);
  if (!rows.ok()) return rows.status();
  if (rows->size() != frames->size()) {
    return absl::InvalidArgumentError(absl::StrCat(csv_path, ": lists ", rows->size(),
                                                   " frames but frames/ holds ", frames->size()));
  }
  std::sort(rows->begin(), rows->end(),
            [](const CsvRow& a, const CsvRow& b) { return a.index < b.index; });
  for (size_t i = 0; i < rows->size(); ++i) {
    const CsvRow& row = (*rows)[i];
    if (row.index != static_cast<int>(i)) {
      return absl::InvalidArgumentError(absl::StrCat(csv_path, ": indices must be 0..",
                                                     rows->size() - 1, " once each (index ",
                                                     row.index, " found where ", i, " expected)"));
    }
    if (!row.file.empty() &&
        fs::path(row.file).filename().string() != fs::path((*frames)[i].file).filename()) {
      return absl::InvalidArgumentError(absl::StrCat(csv_path, ": frame ", i, " is \"", row.file,
                                                     "\" but in file name order it is \"",
                                                     (*frames)[i].file, "\""));
    }
    if (i > 0 && !(row.timestamp_s > (*rows)[i - 1].timestamp_s)) {
      return absl::InvalidArgumentError(absl::StrCat(csv_path, ": timestamp of frame ", i, " (",
                                                     row.timestamp_s, ") does not increase"));
    }
    (*frames)[i].timestamp_s = row.timestamp_s;
  }
  return absl::OkStatus();
}

// ---- the folder ----------------------------------------------------------------------------

// camera.yaml (required) and sequence.yaml (optional; the name defaults to the folder's).
absl::Status ReadCameraAndInfo(const std::string& dir, Sequence* seq) {
  const std::string camera_path = Join(dir, "camera.yaml");
  if (!IsFile(camera_path)) {
    return absl::NotFoundError(absl::StrCat(camera_path, ": required camera.yaml is missing"));
  }
  absl::StatusOr<Camera> camera = ReadCameraYaml(camera_path);
  if (!camera.ok()) return camera.status();
  seq->camera = *std::move(camera);

  const std::string info_path = Join(dir, "sequence.yaml");
  if (IsFile(info_path)) {
    absl::StatusOr<SequenceInfo> info = ReadSequenceYaml(info_path);
    if (!info.ok()) return info.status();
    seq->info = *std::move(info);
  }
  if (seq->info.name.empty()) seq->info.name = fs::path(dir).lexically_normal().filename().string();
  if (seq->info.name.empty()) {
    seq->info.name = fs::path(dir).lexically_normal().parent_path().filename().string();
  }
  return absl::OkStatus();
}

// frames/: every image file, in file name order, timestamps index / fps.
absl::StatusOr<std::vector<FrameEntry>> ListFrames(const std::string& dir, double fps) {
  const std::string frames_dir = Join(dir, "frames");
  if (!IsDir(frames_dir)) {
    return absl::NotFoundError(absl::StrCat(frames_dir, ": required frames/ folder is missing"));
  }
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(frames_dir, ec)) {
    if (!e.is_regular_file()) continue;
    const std::string name = e.path().filename().string();
    if (internal::IsImageExtension(internal::LowerExtension(name))) names.push_back(name);
  }
  if (ec) return absl::InternalError(absl::StrCat(frames_dir, ": cannot list: ", ec.message()));
  if (names.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(frames_dir, ": no frames (.png, .jpg or .jpeg) in the folder"));
  }
  std::sort(names.begin(), names.end());
  std::vector<FrameEntry> frames;
  for (int i = 0; i < static_cast<int>(names.size()); ++i) {
    FrameEntry entry;
    entry.index = i;
    entry.timestamp_s = i / fps;
    entry.file = "frames/" + names[i];
    frames.push_back(std::move(entry));
  }
  return frames;
}

// light.yaml and gt/: poses (one per frame), folds, lumen centres (frame indices within the
// sequence), whether gt/depth holds a PNG.
absl::Status ReadLightAndGroundTruth(const std::string& dir, Sequence* seq) {
  const std::string light_path = Join(dir, "light.yaml");
  if (IsFile(light_path)) {
    absl::StatusOr<LightCalibration> light = ReadLightYaml(light_path);
    if (!light.ok()) return light.status();
    seq->light = *light;
  }
  const std::string poses_path = Join(dir, "gt/poses.txt");
  if (IsFile(poses_path)) {
    absl::StatusOr<std::vector<PoseStamped>> poses = ReadTum(poses_path);
    if (!poses.ok()) return poses.status();
    if (poses->size() != seq->frames.size()) {
      return absl::InvalidArgumentError(absl::StrCat(poses_path, ": holds ", poses->size(),
                                                     " poses but the sequence has ",
                                                     seq->frames.size(), " frames"));
    }
    seq->gt_poses = *std::move(poses);
  }
  const std::string folds_path = Join(dir, "gt/folds.json");
  if (IsFile(folds_path)) {
    absl::StatusOr<FoldSet> folds = ReadFoldsJson(folds_path);
    if (!folds.ok()) return folds.status();
    seq->gt_folds = *std::move(folds);
  }
  const std::string lumen_path = Join(dir, "gt/lumen.csv");
  if (IsFile(lumen_path)) {
    absl::StatusOr<std::vector<LumenTruth>> lumen = ReadLumenCsv(lumen_path);
    if (!lumen.ok()) return lumen.status();
    for (const LumenTruth& row : *lumen) {
      if (row.index >= static_cast<int>(seq->frames.size())) {
        return absl::InvalidArgumentError(absl::StrCat(lumen_path, ": frame index ", row.index,
                                                       " but the sequence has ",
                                                       seq->frames.size(), " frames"));
      }
    }
    seq->gt_lumen = *std::move(lumen);
  }
  const std::string depth_dir = Join(dir, "gt/depth");
  if (IsDir(depth_dir)) {
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(depth_dir, ec)) {
      if (e.is_regular_file() && internal::LowerExtension(e.path().string()) == ".png") {
        seq->has_gt_depth = true;
        break;
      }
    }
  }
  return absl::OkStatus();
}

std::string FrameStem(const FrameEntry& frame) { return fs::path(frame.file).stem().string(); }

}  // namespace

absl::StatusOr<Sequence> ReadSequence(const std::string& dir) {
  if (!IsDir(dir)) return absl::NotFoundError(absl::StrCat("sequence folder ", dir, " not found"));
  Sequence seq;
  seq.dir = dir;
  if (absl::Status s = ReadCameraAndInfo(dir, &seq); !s.ok()) return s;
  absl::StatusOr<std::vector<FrameEntry>> frames = ListFrames(dir, seq.info.fps);
  if (!frames.ok()) return frames.status();
  seq.frames = *std::move(frames);
  const std::string csv_path = Join(dir, "frames.csv");
  if (IsFile(csv_path)) {
    if (absl::Status s = ApplyFramesCsv(csv_path, &seq.frames); !s.ok()) return s;
  }
  if (absl::Status s = ReadLightAndGroundTruth(dir, &seq); !s.ok()) return s;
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

}  // namespace haustra::io
