// Reading a sequence folder (../shared/docs/sequence-format.md). Readers accept any conforming
// sequence and reject a broken one with an error that names the file and the problem.
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "absl/status/statusor.h"
#include "core/io/sequence.h"

namespace haustra::io {

// Reads camera.yaml, sequence.yaml, frames/ (or frames.csv), light.yaml and gt/ (poses.txt,
// folds.json, lumen.csv; depth/ is read on demand with ReadGtDepth).
// frames.csv, when present, must list every file of frames/ once (index 0..n-1, the file
// column may be "frames/000000.png" or "000000.png") with increasing timestamps.
absl::StatusOr<Sequence> ReadSequence(const std::string& dir);

// Decodes one frame as stored (8-bit gray or BGR), checking its size against the camera.
absl::StatusOr<cv::Mat> ReadFrame(const Sequence& seq, int index);

// Ground-truth ray-distance map in mm (CV_32F, 0 = unknown), when gt/depth has it: the file
// with the frame's stem (gt/depth/000003.png for frames/000003.jpg), else gt/depth/NNNNNN.png.
absl::StatusOr<cv::Mat> ReadGtDepth(const Sequence& seq, int index);

}  // namespace haustra::io
