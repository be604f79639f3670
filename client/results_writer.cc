#include "client/results_writer.h"

#include <filesystem>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "core/eval/metrics.h"
#include "core/eval/report.h"
#include "core/io/folds_json.h"
#include "core/io/tum.h"
#include "proto/convert/convert.h"

namespace haustra::client {

// The proto3 JSON form of the server's FrameUpdate (issue 4), so that `haustra eval` and
// `haustra replay` write the same frames.jsonl.
std::string FrameResultJsonLine(const FrameResult& r) { return convert::ToJsonLine(r); }

std::vector<io::PoseStamped> TrajectoryOf(const ReconstructionModel& model) {
  std::vector<io::PoseStamped> out;
  for (const auto& p : model.trajectory) out.push_back({p.timestamp_s, p.world_from_frame});
  return out;
}

io::FoldSet FoldSetOf(const ReconstructionModel& model) {
  io::FoldSet set;
  set.frame = "world";
  set.scale = model.metric_scale ? "metric" : "relative";
  set.folds = model.folds;
  return set;
}

absl::StatusOr<std::unique_ptr<ResultsWriter>> ResultsWriter::Open(const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot create ", dir, ": ", ec.message()));
  std::unique_ptr<ResultsWriter> w(new ResultsWriter(dir));
  w->frames_.open(w->frames_path(), std::ios::out | std::ios::trunc);
  if (!w->frames_) return absl::InternalError(absl::StrCat("cannot write ", w->frames_path()));
  return w;
}

absl::Status ResultsWriter::WriteFrame(const FrameResult& result) {
  frames_ << FrameResultJsonLine(result) << '\n';
  if (!frames_) return absl::InternalError(absl::StrCat("write failed: ", frames_path()));
  return absl::OkStatus();
}

absl::Status ResultsWriter::Finish(const ReconstructionModel& model) {
  frames_.close();
  if (frames_.fail()) return absl::InternalError(absl::StrCat("write failed: ", frames_path()));
  const std::string scale = model.metric_scale ? "scale: metric" : "scale: relative";
  if (auto s = io::WriteTum(trajectory_path(), TrajectoryOf(model), {scale}); !s.ok()) return s;
  return io::WriteFoldsJson(folds_path(), FoldSetOf(model));
}

absl::StatusOr<std::string> ScoreResults(const io::Sequence& seq, const ResultsWriter& writer) {
  absl::StatusOr<eval::Reconstruction> rec = eval::ReadReconstruction(
      writer.trajectory_path(), writer.folds_path(), writer.frames_path());
  if (!rec.ok()) return rec.status();
  absl::StatusOr<eval::EvalReport> report = eval::Evaluate(seq, *rec);
  if (!report.ok()) {
    return absl::Status(report.status().code(),
                        absl::StrCat("scoring: ", report.status().message()));
  }
  const std::string path = writer.dir() + "/report.json";
  std::ofstream json(path);
  json << eval::ReportToJson(*report) << "\n";
  if (!json) return absl::InternalError(absl::StrCat("cannot write ", path));
  return eval::FormatPaperTables(*report);
}

}  // namespace haustra::client
