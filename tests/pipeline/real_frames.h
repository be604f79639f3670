// Real frames from the shared data folder for the image stages' tests (lumen_test,
// contours_test), and a debug PNG of a frame's lumen and fold contours. Nothing is known about
// the true folds of these frames: the tests assert only what must hold for any input.
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <ostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <system_error>
#include <vector>

#include "core/pipeline/contours.h"

namespace haustra::real_frames {

struct RealSet {
  std::string name;
  std::string dir;                // folder of frames, relative to the shared data folder
  std::string prefix, extension;  // files taken: prefix*extension
  std::string mask;               // valid mask file relative to the data folder; "" = all valid
  int max_frames = 6;             // at most this many frames, spread over the sequence
};

// gtest prints a parameter with this (else as raw bytes, pointers included, in the test names).
inline void PrintTo(const RealSet& set, std::ostream* os) { *os << set.name; }

// The sets the image stages run on.
inline std::vector<RealSet> SharedSets() {
  return {RealSet{"sinus", "real/sinus-endoscopy-35/frames", "", ".jpg",
                  "real/sinus-endoscopy-35/mask.png", 6},
          RealSet{"simcol", "real/simcol3d-10/frames", "", ".png", "", 5},
          RealSet{"capsule", "calibration/endoslam-capsule/PillCam/Cam1", "frameId_", ".png", "",
                  3}};
}

inline std::vector<std::string> ListFrames(const std::filesystem::path& dir, const RealSet& set) {
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    if (n.rfind(set.prefix, 0) != 0 || n.size() < set.extension.size() ||
        n.compare(n.size() - set.extension.size(), set.extension.size(), set.extension) != 0) {
      continue;
    }
    files.push_back(n);
  }
  std::sort(files.begin(), files.end());
  // Spread the frames taken over the sequence.
  if (static_cast<int>(files.size()) > set.max_frames) {
    std::vector<std::string> picked;
    for (int i = 0; i < set.max_frames; ++i) {
      picked.push_back(files[i * files.size() / set.max_frames]);
    }
    files = picked;
  }
  return files;
}

struct RealFrame {
  std::string name;  // file name
  cv::Mat gray;      // CV_8UC1
  cv::Mat mask;      // CV_8UC1, 255 = valid; empty = all valid
};

// The set's frames with their valid mask. Empty, with *skip_reason set, when the data is absent;
// a file that cannot be read is a test failure.
inline std::vector<RealFrame> LoadFrames(const RealSet& set, std::string* skip_reason) {
  const std::filesystem::path root(HAUSTRA_SHARED_DATA_DIR);
  const std::filesystem::path dir = root / set.dir;
  if (!std::filesystem::is_directory(dir)) {
    *skip_reason = "real frames not available: " + dir.string() + " is absent";
    return {};
  }
  const std::vector<std::string> files = ListFrames(dir, set);
  if (files.empty()) {
    *skip_reason = "no frames in " + dir.string();
    return {};
  }
  cv::Mat set_mask;
  if (!set.mask.empty()) {
    set_mask = cv::imread((root / set.mask).string(), cv::IMREAD_GRAYSCALE);
    if (set_mask.empty()) {
      ADD_FAILURE() << "cannot read " << (root / set.mask);
      return {};
    }
  }
  std::vector<RealFrame> frames;
  for (const std::string& name : files) {
    RealFrame frame{name, cv::imread((dir / name).string(), cv::IMREAD_GRAYSCALE), cv::Mat()};
    if (frame.gray.empty()) {
      ADD_FAILURE() << "cannot read " << (dir / name);
      continue;
    }
    if (!set_mask.empty()) {
      if (set_mask.size() != frame.gray.size()) {
        ADD_FAILURE() << name << " is not of its set's mask size";
        continue;
      }
      cv::compare(set_mask, 127, frame.mask, cv::CMP_GT);
    }
    frames.push_back(std::move(frame));
  }
  return frames;
}

// True when p rounds to a pixel inside the image and the mask (empty mask = all valid).
inline bool InsideValid(const Eigen::Vector2d& p, const cv::Mat& gray, const cv::Mat& mask) {
  const int x = static_cast<int>(std::lround(p.x())), y = static_cast<int>(std::lround(p.y()));
  if (x < 0 || y < 0 || x >= gray.cols || y >= gray.rows) return false;
  return mask.empty() || mask.at<uint8_t>(y, x) != 0;
}

// Draws the lumen outline (blue), closed folds (green) and partial folds (red) into a PNG under
// $HAUSTRA_DEBUG_PNG_DIR when that is set (for looking at results; nothing is asserted).
inline void MaybeDumpPng(const std::string& name, const cv::Mat& gray, const Lumen& lumen,
                         const std::vector<FoldContour2d>& contours) {
  const char* dir = std::getenv("HAUSTRA_DEBUG_PNG_DIR");
  if (dir == nullptr || *dir == 0) return;
  cv::Mat bgr;
  cv::cvtColor(gray, bgr, cv::COLOR_GRAY2BGR);
  const int thick = std::max(1, std::min(gray.cols, gray.rows) / 320);
  if (lumen.found) {
    std::vector<cv::Point> poly;
    for (const Eigen::Vector2d& p : lumen.outline_px) poly.emplace_back(p.x(), p.y());
    if (!poly.empty()) cv::polylines(bgr, poly, true, cv::Scalar(255, 0, 0), thick);
    cv::circle(bgr, cv::Point(lumen.centre_px.x(), lumen.centre_px.y()), 3 * thick,
               cv::Scalar(255, 255, 0), cv::FILLED);
  }
  for (const FoldContour2d& c : contours) {
    std::vector<cv::Point> poly;
    for (const Eigen::Vector2d& p : c.points_px) poly.emplace_back(p.x(), p.y());
    cv::polylines(bgr, poly, c.closed, c.closed ? cv::Scalar(0, 255, 0) : cv::Scalar(0, 0, 255),
                  thick);
  }
  cv::imwrite(std::string(dir) + "/" + name + ".png", bgr);
}

}  // namespace haustra::real_frames
