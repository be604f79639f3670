// haustra replay: streams a sequence folder, a video or an image glob through a server and
// writes what `haustra eval` writes, from the server's updates converted back to core types.
#include <glob.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "client/net_client.h"
#include "client/net_commands.h"
#include "client/results_writer.h"
#include "core/io/camera_yaml.h"
#include "core/io/sequence_reader.h"
#include "proto/convert/convert.h"

namespace haustra::client {
namespace {

absl::StatusOr<std::string> ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot read"));
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

bool IsGlob(const std::string& s) { return s.find_first_of("*?[") != std::string::npos; }

// Frames of a source, in order.
struct Source {
  Camera camera;
  std::optional<LightCalibration> light;
  std::shared_ptr<const io::Sequence> sequence;  // folder sources
  int frame_count = std::numeric_limits<int>::max();  // unknown for videos
  std::function<absl::StatusOr<EncodedFrame>(int)> frame_at;
};

absl::StatusOr<Source> OpenSource(const ReplayArgs& args) {
  Source source;
  std::error_code ec;
  if (std::filesystem::is_directory(args.source, ec)) {
    absl::StatusOr<io::Sequence> seq = io::ReadSequence(args.source);
    if (!seq.ok()) return seq.status();
    source.sequence = std::make_shared<const io::Sequence>(*std::move(seq));
    source.camera = source.sequence->camera;
    source.light = source.sequence->light;
    if (!args.camera.empty()) {
      absl::StatusOr<Camera> camera = io::ReadCameraYaml(args.camera);
      if (!camera.ok()) return camera.status();
      source.camera = *camera;
    }
    source.frame_count = static_cast<int>(source.sequence->frames.size());
    std::shared_ptr<const io::Sequence> s = source.sequence;
    source.frame_at = [s](int i) -> absl::StatusOr<EncodedFrame> {
      absl::StatusOr<std::string> bytes = ReadBytes(s->dir + "/" + s->frames[i].file);
      if (!bytes.ok()) return bytes.status();
      return EncodedFrame{*std::move(bytes), i, s->frames[i].timestamp_s};
    };
    return source;
  }
  if (args.camera.empty()) {
    return absl::InvalidArgumentError(
        "a video or image glob needs --camera FILE (camera.yaml of the sequence format)");
  }
  absl::StatusOr<Camera> camera = io::ReadCameraYaml(args.camera);
  if (!camera.ok()) return camera.status();
  source.camera = *camera;
  const double fps = args.fps > 0.0 ? args.fps : 5.0;
  if (IsGlob(args.source)) {
    glob_t matches{};
    const int rc = glob(args.source.c_str(), 0, nullptr, &matches);
    std::vector<std::string> files;
    if (rc == 0) {
      for (size_t i = 0; i < matches.gl_pathc; ++i) files.emplace_back(matches.gl_pathv[i]);
    }
    globfree(&matches);
    if (files.empty()) return absl::NotFoundError(absl::StrCat(args.source, ": no file matches"));
    std::sort(files.begin(), files.end());
    source.frame_count = static_cast<int>(files.size());
    source.frame_at = [files, fps](int i) -> absl::StatusOr<EncodedFrame> {
      absl::StatusOr<std::string> bytes = ReadBytes(files[i]);
      if (!bytes.ok()) return bytes.status();
      return EncodedFrame{*std::move(bytes), i, i / fps};
    };
    return source;
  }
  auto capture = std::make_shared<cv::VideoCapture>(args.source);
  if (!capture->isOpened()) {
    return absl::NotFoundError(
        absl::StrCat(args.source, ": neither a sequence folder, an image glob nor a video"));
  }
  const double video_fps = capture->get(cv::CAP_PROP_FPS) > 0 ? capture->get(cv::CAP_PROP_FPS) : fps;
  source.frame_at = [capture, video_fps](int i) -> absl::StatusOr<EncodedFrame> {
    cv::Mat image;
    if (!capture->read(image) || image.empty()) return absl::OutOfRangeError("end of video");
    std::vector<uchar> png;
    if (!cv::imencode(".png", image, png)) return absl::InternalError("cannot encode a frame");
    return EncodedFrame{std::string(png.begin(), png.end()), i, i / video_fps};
  };
  return source;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t k = static_cast<size_t>(std::min<double>(v.size() - 1, std::ceil(p / 100.0 * v.size()) - 1));
  return v[k];
}

absl::Status WritePly(const std::string& path, const std::vector<std::pair<int, Points3d>>& lines,
                      const std::vector<bool>& closed) {
  std::ofstream out(path);
  size_t vertices = 0, edges = 0;
  for (size_t i = 0; i < lines.size(); ++i) {
    const size_t n = lines[i].second.size();
    vertices += n;
    if (n >= 2) edges += closed[i] ? n : n - 1;
  }
  out << "ply\nformat ascii 1.0\ncomment haustra fold contours, world frame\n"
      << "element vertex " << vertices << "\nproperty double x\nproperty double y\n"
      << "property double z\nproperty int label\nelement edge " << edges
      << "\nproperty int vertex1\nproperty int vertex2\nend_header\n";
  out.precision(17);
  for (const auto& [label, points] : lines) {
    for (const Eigen::Vector3d& p : points) {
      out << p.x() << ' ' << p.y() << ' ' << p.z() << ' ' << label << '\n';
    }
  }
  size_t base = 0;
  for (size_t i = 0; i < lines.size(); ++i) {
    const size_t n = lines[i].second.size();
    for (size_t k = 0; n >= 2 && k + 1 < n; ++k) out << base + k << ' ' << base + k + 1 << '\n';
    if (n >= 2 && closed[i]) out << base + n - 1 << ' ' << base << '\n';
    base += n;
  }
  if (!out) return absl::InternalError(absl::StrCat(path, ": cannot write"));
  return absl::OkStatus();
}

// "frames 3, 7-9 have no update" (the source's frames that never got one), or "every frame
// has its update".
std::string MissingFramesText(const StreamResult& result, int total) {
  std::vector<int64_t> missing = result.missing_indices;
  int64_t last_taken = -1;
  for (const v1::FrameUpdate& u : result.updates) last_taken = std::max(last_taken, u.index());
  for (int64_t i : missing) last_taken = std::max(last_taken, i);
  const bool known = total != std::numeric_limits<int>::max();
  const int64_t never_sent = known ? total - 1 - last_taken : 0;
  if (missing.empty() && never_sent <= 0) return "every frame has its update";
  std::string text;
  for (size_t i = 0; i < missing.size();) {
    size_t j = i;
    while (j + 1 < missing.size() && missing[j + 1] == missing[j] + 1) ++j;
    absl::StrAppend(&text, text.empty() ? "" : ", ", missing[i]);
    if (j > i) absl::StrAppend(&text, "-", missing[j]);
    i = j + 1;
  }
  std::string out;
  if (!text.empty()) out = absl::StrCat("frames ", text, " were sent and have no update");
  if (never_sent > 0) {
    absl::StrAppend(&out, out.empty() ? "" : "; ", "frames ", last_taken + 1, "-", total - 1,
                    " were never sent");
  }
  return out;
}

// What can be rebuilt of the model when the server cannot give it (it restarted or is gone):
// the trajectory of the posed updates, without folds.
ReconstructionModel ModelFromUpdates(const std::vector<v1::FrameUpdate>& updates) {
  ReconstructionModel model;
  for (const v1::FrameUpdate& u : updates) {
    absl::StatusOr<FrameResult> frame = convert::FromProto(u);
    if (!frame.ok() || !frame->has_pose) continue;
    model.metric_scale = frame->metric_scale;
    model.travel_distance_mm = frame->travel_distance_mm;
    model.distance_from_start_mm = frame->distance_from_start_mm;
    model.trajectory.push_back({frame->index, frame->timestamp_s, frame->world_from_frame});
  }
  std::sort(model.trajectory.begin(), model.trajectory.end(),
            [](const TrajectoryPoint& a, const TrajectoryPoint& b) { return a.index < b.index; });
  return model;
}

}  // namespace

int RunReplay(const ReplayArgs& args) {
  absl::StatusOr<Source> source = OpenSource(args);
  if (!source.ok()) {
    std::cerr << "haustra replay: " << source.status().message() << "\n";
    return 2;
  }
  absl::StatusOr<std::unique_ptr<v1::Reconstruction::Stub>> stub =
      ConnectReconstruction(args.server, args.security);
  if (!stub.ok()) {
    std::cerr << "haustra replay: " << stub.status().message() << "\n";
    return 2;
  }
  absl::StatusOr<v1::SessionConfig> config = MakeSessionConfig(
      source->camera, source->light, args.pipeline, args.depth_model, args.label);
  if (!config.ok()) {
    std::cerr << "haustra replay: " << config.status().message() << "\n";
    return 2;
  }

  const bool progress = !args.quiet && isatty(STDERR_FILENO);
  const int total = source->frame_count;
  std::vector<double> latencies;
  int received = 0;
  const auto start = std::chrono::steady_clock::now();
  StreamOptions options;
  options.fps = args.fps;
  options.session_id = RandomUuid();
  options.max_reconnects = args.reconnects;
  options.reopen_lost_session = !args.no_reopen;
  options.on_new_session = [&](const std::string& lost_id, const std::string& new_id,
                               int64_t first_index) {
    if (progress) std::fprintf(stderr, "\n");
    std::fprintf(stderr,
                 "haustra replay: session %s is gone from the server (restarted?); opened session "
                 "%s for the frames from %lld on (a new world frame starts there)\n",
                 lost_id.c_str(), new_id.c_str(), static_cast<long long>(first_index));
  };
  options.on_refused = [&](const grpc::Status& refused, const std::string& new_id) {
    if (progress) std::fprintf(stderr, "\n");
    std::fprintf(stderr, "haustra replay: %s; opening session %s instead\n",
                 refused.error_message().c_str(), new_id.c_str());
    options.session_id = new_id;
  };
  options.on_reconnect = [&](const grpc::Status& dropped, int attempt) {
    if (progress) std::fprintf(stderr, "\n");
    std::fprintf(stderr, "haustra replay: stream ended with %d (%s); resuming session %s (%d of %d)\n",
                 static_cast<int>(dropped.error_code()), dropped.error_message().c_str(),
                 options.session_id.c_str(), attempt, args.reconnects);
  };
  options.on_update = [&](const v1::FrameUpdate& update, double latency_ms) {
    ++received;
    latencies.push_back(latency_ms);
    if (!progress) return;
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const bool known = total != std::numeric_limits<int>::max();
    const int width = 30;
    const int filled = known && total > 0 ? received * width / total : 0;
    std::fprintf(stderr, "\r[%s%s] %d%s%s frames  %.1f frames/s  latency %.0f ms (p95 %.0f)   ",
                 std::string(filled, '#').c_str(), std::string(width - filled, '.').c_str(),
                 received, known ? "/" : "", known ? std::to_string(total).c_str() : "",
                 elapsed > 0 ? received / elapsed : 0.0, latency_ms, Percentile(latencies, 95));
  };
  StreamResult result = StreamSession(stub->get(), *config, total, source->frame_at, options);
  if (progress) std::fprintf(stderr, "\n");
  // On a failure everything received so far is still written (below), and the frames without
  // an update are named.
  const bool stream_ok = result.status.ok();
  if (!stream_ok) {
    std::cerr << "haustra replay: stream ended with " << result.status.error_code() << ": "
              << result.status.error_message() << "\n";
    std::cerr << "haustra replay: " << result.updates.size() << " updates received; "
              << MissingFramesText(result, total) << "\n";
  }
  absl::StatusOr<ReconstructionModel> model = FetchModel(stub->get(), result.session_id);
  if (!model.ok()) {
    std::cerr << "haustra replay: model: " << model.status().message()
              << "; writing the trajectory from the updates received, without folds\n";
    model = ModelFromUpdates(result.updates);
  } else if (result.sessions.size() <= 1) {
    // A long session's model carries every k-th pose (ModelHeader.trajectory_stride); the
    // updates carry them all.
    ReconstructionModel from_updates = ModelFromUpdates(result.updates);
    if (from_updates.trajectory.size() > model->trajectory.size()) {
      model->trajectory = std::move(from_updates.trajectory);
    }
  }
  std::sort(result.updates.begin(), result.updates.end(),
            [](const v1::FrameUpdate& a, const v1::FrameUpdate& b) { return a.index() < b.index(); });
  std::map<std::string, int> statuses;
  int failed = 0;
  for (const v1::FrameUpdate& u : result.updates) {
    if (u.status() == v1::FRAME_STATUS_ERROR) ++failed;
    std::string name = v1::FrameStatus_Name(u.status());
    ++statuses[absl::AsciiStrToLower(name.substr(std::string("FRAME_STATUS_").size()))];
  }
  std::string sessions_text = result.session_id;
  if (result.sessions.size() > 1) {
    sessions_text.clear();
    for (const SessionSpan& span : result.sessions) {
      absl::StrAppend(&sessions_text, sessions_text.empty() ? "" : ", ", span.session_id,
                      " from frame ", span.first_index);
    }
  }
  std::printf("%s: %zu frames via %s (session %s), %.1f frames/s, latency p50 %.1f ms p95 %.1f "
              "ms p99 %.1f ms, scale %s, %zu poses, %zu folds\n",
              args.source.c_str(), result.updates.size(), args.server.c_str(),
              sessions_text.c_str(),
              result.elapsed_s > 0 ? result.updates.size() / result.elapsed_s : 0.0,
              Percentile(result.latency_ms, 50), Percentile(result.latency_ms, 95),
              Percentile(result.latency_ms, 99), model->metric_scale ? "metric" : "relative",
              model->trajectory.size(), model->folds.size());
  std::printf("frame status:");
  for (const auto& [k, v] : statuses) std::printf(" %s %d", k.c_str(), v);
  std::printf("\n");

  int rc = failed > 0 || !stream_ok ? 1 : 0;
  if (!args.out.empty()) {
    absl::StatusOr<std::unique_ptr<ResultsWriter>> writer = ResultsWriter::Open(args.out);
    if (!writer.ok()) {
      std::cerr << "haustra replay: " << writer.status().message() << "\n";
      return 1;
    }
    std::vector<std::pair<int, Points3d>> contour_lines;
    std::vector<bool> contour_closed;
    for (const v1::FrameUpdate& u : result.updates) {
      absl::StatusOr<FrameResult> frame = convert::FromProto(u);
      if (!frame.ok()) {
        std::cerr << "haustra replay: " << frame.status().message() << "\n";
        return 1;
      }
      if (absl::Status s = (*writer)->WriteFrame(*frame); !s.ok()) {
        std::cerr << "haustra replay: " << s.message() << "\n";
        return 1;
      }
      if (frame->has_pose) {
        for (const FoldContour& c : frame->contours) {
          contour_lines.emplace_back(c.label, c.points_world_mm);
          contour_closed.push_back(c.closed);
        }
      }
    }
    if (absl::Status s = (*writer)->Finish(*model); !s.ok()) {
      std::cerr << "haustra replay: " << s.message() << "\n";
      return 1;
    }
    std::vector<std::pair<int, Points3d>> fold_lines;
    std::vector<bool> fold_closed;
    for (const RegisteredFold& f : model->folds) {
      fold_lines.emplace_back(f.label, f.points_world_mm);
      fold_closed.push_back(f.closed);
    }
    for (const auto& s : {WritePly(args.out + "/contours.ply", contour_lines, contour_closed),
                          WritePly(args.out + "/folds.ply", fold_lines, fold_closed)}) {
      if (!s.ok()) {
        std::cerr << "haustra replay: " << s.message() << "\n";
        return 1;
      }
    }
    std::printf("wrote %s/{trajectory.tum,folds.json,frames.jsonl,contours.ply,folds.ply}\n",
                args.out.c_str());
    const io::Sequence* seq = source->sequence.get();
    if (seq) {  // as `haustra eval`: without gt/ the front end alone is scored
      absl::StatusOr<std::string> tables = client::ScoreResults(*seq, **writer);
      if (!tables.ok()) {
        std::cerr << "haustra replay: " << tables.status().message() << "\n";
        return 1;
      }
      std::printf("%s", tables->c_str());
    }
  }
  if (stream_ok) {
    if (absl::Status s = CloseSession(stub->get(), result.session_id); !s.ok()) {
      std::cerr << "haustra replay: closing the session: " << s.message() << "\n";
    }
  }
  if (failed > 0) std::cerr << "haustra replay: " << failed << " frames failed on the server\n";
  return rc;
}

}  // namespace haustra::client
