#include "client/results_writer.h"

#include <filesystem>
#include <system_error>

#include "absl/strings/str_cat.h"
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

}  // namespace haustra::client
