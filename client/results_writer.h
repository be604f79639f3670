// Writes a session's results into an output folder, from core types only, so that the offline
// evaluator (`haustra eval`) and the replay client share one writer:
//   trajectory.tum  TUM lines "timestamp tx ty tz qx qy qz qw" (world_from_frame, mm or relative
//                   units) for every frame that has a pose; first line "# scale: metric" or
//                   "# scale: relative".
//   folds.json      the gt/folds.json layout (../shared/docs/sequence-format.md) plus "scale"
//                   ("metric" / "relative") and per fold "closed", "first_frame", "last_frame".
//   frames.jsonl    one JSON object per processed frame (the FrameUpdate JSON described below).
//   report.json     (ScoreResults) those three files scored against the sequence with core/eval.
//
// frames.jsonl: one line per processed frame, the proto3 JSON form (snake_case field names,
// default values printed) of haustra.v1.FrameUpdate as proto/haustra/v1/haustra.proto documents
// it; produced by FrameResultJsonLine alone (proto/convert: convert::ToJsonLine).
#pragma once

#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/io/sequence.h"
#include "core/pipeline/reconstructor.h"

namespace haustra::client {

// One frames.jsonl line (no trailing newline).
std::string FrameResultJsonLine(const FrameResult& result);

// The model's trajectory and folds in the io types.
std::vector<io::PoseStamped> TrajectoryOf(const ReconstructionModel& model);
io::FoldSet FoldSetOf(const ReconstructionModel& model);

class ResultsWriter {
 public:
  // Creates dir (and parents) and opens dir/frames.jsonl for writing (truncates).
  static absl::StatusOr<std::unique_ptr<ResultsWriter>> Open(const std::string& dir);

  absl::Status WriteFrame(const FrameResult& result);
  // Writes trajectory.tum and folds.json and closes frames.jsonl.
  absl::Status Finish(const ReconstructionModel& model);

  const std::string& dir() const { return dir_; }
  std::string trajectory_path() const { return dir_ + "/trajectory.tum"; }
  std::string folds_path() const { return dir_ + "/folds.json"; }
  std::string frames_path() const { return dir_ + "/frames.jsonl"; }

 private:
  explicit ResultsWriter(std::string dir) : dir_(std::move(dir)) {}
  std::string dir_;
  std::ofstream frames_;
};

// Scores the files the writer wrote (what an outside checker would read: trajectory.tum,
// folds.json, frames.jsonl) against the sequence with core/eval, writes dir/report.json and
// returns the report's tables (eval::FormatPaperTables). Call after Finish. Without gt/ only
// the front end is scored.
absl::StatusOr<std::string> ScoreResults(const io::Sequence& seq, const ResultsWriter& writer);

}  // namespace haustra::client
