#include "core/io/files.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>
#include <utility>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"

namespace haustra::io::internal {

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
  if (!out) return CannotOpenForWriting(path);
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

bool ParseDouble(absl::string_view text, double* out) {
  return absl::SimpleAtod(absl::StripAsciiWhitespace(text), out) && std::isfinite(*out);
}

absl::StatusOr<std::vector<DataLine>> ReadDataLines(const std::string& path) {
  absl::StatusOr<std::string> text = ReadText(path);
  if (!text.ok()) return text.status();
  std::vector<DataLine> lines;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(*text, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || line.front() == '#') continue;
    lines.push_back(DataLine{line_number, std::string(line)});
  }
  return lines;
}

absl::StatusOr<std::vector<CsvLine>> ReadCsvLines(const std::string& path) {
  absl::StatusOr<std::vector<DataLine>> lines = ReadDataLines(path);
  if (!lines.ok()) return lines.status();
  std::vector<CsvLine> csv;
  for (const DataLine& line : *lines) {
    CsvLine row{line.line_number, absl::StrSplit(line.text, ',')};
    for (std::string& s : row.fields) s = std::string(absl::StripAsciiWhitespace(s));
    csv.push_back(std::move(row));
  }
  return csv;
}

absl::Status WriteImage(const std::string& path, const cv::Mat& image,
                        const std::vector<int>& params) {
  try {
    if (!cv::imwrite(path, image, params)) {
      return absl::InternalError(absl::StrCat("cannot write image ", path));
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("cannot write image ", path, ": ", e.what()));
  }
  return absl::OkStatus();
}

absl::Status CannotOpenForWriting(const std::string& path) {
  return absl::InternalError(absl::StrCat("cannot open ", path, " for writing"));
}

absl::Status CannotWrite(const std::string& path, const std::string& what) {
  return absl::InternalError(absl::StrCat("cannot write ", path, ": ", what));
}

// ---- cv::FileStorage YAML ------------------------------------------------------------------

absl::StatusOr<cv::FileStorage> OpenYamlForRead(const std::string& path) {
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

absl::Status BadYaml(const std::string& path, const std::string& what, const std::string& error) {
  return absl::InvalidArgumentError(absl::StrCat(path, ": bad ", what, ": ", error));
}

bool HasValue(const cv::FileNode& node) { return !node.empty() && !node.isNone(); }

namespace {

absl::StatusOr<std::vector<double>> MatrixNumbers(const cv::FileNode& node,
                                                  const std::string& key) {
  cv::Mat m;
  node >> m;
  if (m.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" is not a matrix"));
  }
  m.convertTo(m, CV_64F);
  m = m.reshape(1, 1);
  return std::vector<double>(m.ptr<double>(0), m.ptr<double>(0) + m.total());
}

}  // namespace

absl::StatusOr<std::vector<double>> ReadNumbers(const cv::FileNode& node, const std::string& key) {
  std::vector<double> values;
  if (!HasValue(node)) {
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
    absl::StatusOr<std::vector<double>> m = MatrixNumbers(node, key);
    if (!m.ok()) return m.status();
    values = *std::move(m);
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
  if (!HasValue(node)) {
    return absl::InvalidArgumentError(absl::StrCat("missing key \"", key, "\""));
  }
  if (!node.isString()) {
    return absl::InvalidArgumentError(absl::StrCat("key \"", key, "\" must be a string"));
  }
  return node.string();
}

}  // namespace haustra::io::internal
