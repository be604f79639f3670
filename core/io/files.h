// File helpers shared by core/io's readers and writers (not part of its interface): paths,
// whole-file text, images and cv::FileStorage YAML nodes, each failure an absl::Status that
// names the file.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace haustra::io::internal {

// ---- paths and text ------------------------------------------------------------------------

std::string Join(const std::string& dir, const std::string& rel);
bool IsFile(const std::string& path);
bool IsDir(const std::string& path);
std::string LowerExtension(const std::string& path);  // ".png", ".jpg", ... (lower case)
bool IsImageExtension(const std::string& ext);        // .png, .jpg or .jpeg
absl::Status EnsureDir(const std::string& dir);       // creates it and its parents
absl::Status WriteText(const std::string& path, const std::string& text);
absl::StatusOr<std::string> ReadText(const std::string& path);
// The status with "path: " before its message (OK stays OK).
absl::Status WithFile(const std::string& path, const absl::Status& status);
// A finite number, surrounding white space allowed.
bool ParseDouble(absl::string_view text, double* out);

// A line-oriented text file (TUM, frames.csv, gt/lumen.csv): its lines stripped of surrounding
// white space, without the blank ones and those starting with '#'.
struct DataLine {
  int line_number = 0;  // 1-based, for messages
  std::string text;
};
absl::StatusOr<std::vector<DataLine>> ReadDataLines(const std::string& path);
// The same for a comma-separated file, each field stripped of surrounding white space.
struct CsvLine {
  int line_number = 0;  // 1-based, for messages
  std::vector<std::string> fields;
};
absl::StatusOr<std::vector<CsvLine>> ReadCsvLines(const std::string& path);

// ---- images --------------------------------------------------------------------------------

absl::Status WriteImage(const std::string& path, const cv::Mat& image,
                        const std::vector<int>& params = {});

// ---- cv::FileStorage YAML ------------------------------------------------------------------

// Opens a YAML file for reading; plain YAML (without OpenCV's "%YAML:1.0" directive, or with
// a standard "%YAML 1.x" one) is accepted.
absl::StatusOr<cv::FileStorage> OpenYamlForRead(const std::string& path);
// True when the key is present with a value.
bool HasValue(const cv::FileNode& node);
// A numeric node: a plain number, a sequence of numbers or an !!opencv-matrix; all finite.
absl::StatusOr<std::vector<double>> ReadNumbers(const cv::FileNode& node, const std::string& key);
absl::StatusOr<double> ReadNumber(const cv::FileNode& node, const std::string& key);
absl::StatusOr<int> ReadInt(const cv::FileNode& node, const std::string& key);
absl::StatusOr<std::string> ReadString(const cv::FileNode& node, const std::string& key);

// InvalidArgument "<path>: bad <what>: <error>".
absl::Status BadYaml(const std::string& path, const std::string& what, const std::string& error);

// Opens path as YAML (OpenYamlForRead) and returns read(yaml); a cv::Exception thrown while
// reading becomes InvalidArgument "<path>: bad <what>: <exception>".
template <typename T, typename Fn>
absl::StatusOr<T> ReadYaml(const std::string& path, const std::string& what, Fn&& read) {
  absl::StatusOr<cv::FileStorage> yaml = OpenYamlForRead(path);
  if (!yaml.ok()) return yaml.status();
  try {
    return read(*yaml);
  } catch (const cv::Exception& e) {
    return BadYaml(path, what, e.what());
  }
}
absl::Status CannotOpenForWriting(const std::string& path);                  // InternalError
absl::Status CannotWrite(const std::string& path, const std::string& what);  // InternalError

// Runs a cv::FileStorage write into path, turning cv::Exception into a Status naming the file.
template <typename Fn>
absl::Status WriteYaml(const std::string& path, Fn&& fn) {
  try {
    cv::FileStorage fs(path, cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML);
    if (!fs.isOpened()) return CannotOpenForWriting(path);
    fn(fs);
    fs.release();
  } catch (const cv::Exception& e) {
    return CannotWrite(path, e.what());
  }
  return absl::OkStatus();
}

}  // namespace haustra::io::internal
