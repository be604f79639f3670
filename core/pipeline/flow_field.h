// A dense optical flow kept at the resolution it was computed at, read at input pixels. The
// flow's working size is a fraction of a large frame's (ComputeFlowField), and its users read it
// at a few thousand points (grid rays, contour points): upsampling it to the frame's size made a
// field of 8 bytes per input pixel per frame, only to be sampled and, as the next frame's start,
// downsampled again.
#pragma once

#include <utility>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace haustra {

struct FlowField {
  FlowField() = default;
  // A flow at the input resolution (CV_32FC2, (dx, dy) in px); implicit, so that a full-size
  // flow can be passed where a FlowField is read.
  FlowField(cv::Mat at_input_resolution)  // NOLINT(google-explicit-constructor)
      : field(std::move(at_input_resolution)), input_size(field.size()) {}
  FlowField(cv::Mat working_field, cv::Size input) : field(std::move(working_field)), input_size(input) {}

  // CV_32FC2 at the working size; (dx, dy) in input pixels.
  cv::Mat field;
  cv::Size input_size;

  bool empty() const { return field.empty(); }
  // The flow (input px) at input pixel p: bilinear at p's working position (pixel centres
  // aligned, as cv::resize's INTER_LINEAR maps them), clamped to the field's border; zero for an
  // empty field.
  Eigen::Vector2d At(const Eigen::Vector2d& p) const;
  // The field at the input resolution (cv::resize, INTER_LINEAR).
  cv::Mat AtInputResolution() const;
};

}  // namespace haustra
