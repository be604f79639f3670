// One capsule session: its configuration, its Reconstructor, the frames accepted and the
// updates not yet delivered. Frames run on the session's SerialQueue (in order, on the shared
// worker pool); the Reconstructor is touched only from there. A stream attaches as the
// session's StreamSink; updates wait in the session's outbox, so a dropped stream loses none:
// the next stream (resume) delivers them.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/time/time.h"
#include "core/pipeline/reconstructor.h"
#include "haustra/v1/haustra.pb.h"
#include "server/load.h"
#include "server/worker_pool.h"

namespace haustra::server {

// What a session tells the stream attached to it. Called without any session lock held.
class StreamSink {
 public:
  virtual ~StreamSink() = default;
  // An update was added to the outbox.
  virtual void OnUpdateReady() = 0;
  // The stream lost the session: it was closed (CloseSession, idle expiry, shutdown) or taken
  // over by a newer stream (a resume). Finish with this status.
  virtual void OnSessionClosed(const absl::Status& status) = 0;
};

class Session : public std::enable_shared_from_this<Session> {
 public:
  // resume_window: updates kept after writing, to re-send on resume.
  // meter / load (optional): where the session's frames' rates, worker times and latencies go.
  Session(std::string id, std::string owner, v1::SessionConfig config,
          std::unique_ptr<Reconstructor> reconstructor, WorkerPool* pool, absl::Time now,
          int resume_window, LoadMeter* meter = nullptr,
          std::shared_ptr<SessionLoad> load = nullptr);

  const std::string& id() const { return id_; }
  const std::string& owner() const { return owner_; }
  const v1::SessionConfig& config() const { return config_; }
  int camera_width_px() const { return config_.camera().width_px(); }
  int camera_height_px() const { return config_.camera().height_px(); }

  // Attaches a stream. NOT_FOUND when closed. When another stream is attached: with take_over
  // that stream is told it lost the session (ABORTED) and the new one has it from now on, the
  // update the old one was writing included; without, FAILED_PRECONDITION.
  absl::Status Attach(std::weak_ptr<StreamSink> sink, const StreamSink* raw, bool take_over);
  // Detaches that stream (no-op if another is attached); the idle clock starts at now.
  void Detach(const StreamSink* raw, absl::Time now);

  // Accepts a frame from the attached stream `raw` (index must be >= next_frame_index()) and
  // queues it for processing. ABORTED when `raw` is no longer the attached stream.
  absl::Status AcceptFrame(v1::Frame frame, const StreamSink* raw);
  int64_t next_frame_index() const;
  // Frames accepted whose update has not been delivered yet (a write in flight counts).
  int64_t undelivered() const;
  // Frames accepted whose update was never handed to a stream: undelivered() less the write in
  // flight, which a client may already have read before the server hears it completed.
  int64_t unwritten() const;

  // Outbox, for the attached stream `raw` only (others get nothing, and what they report is
  // ignored): a copy of the next update to write, which stays first in the outbox until
  // Delivered; at most one is out at a time.
  std::optional<v1::StreamResponse> TakeUpdate(const StreamSink* raw);
  void Delivered(const StreamSink* raw);  // written successfully
  // On resume: queues the kept updates with an index above last_received_index again, ahead
  // of the ones not yet written, and counts those not yet written up to it as delivered.
  void Resend(int64_t last_received_index);
  void ReturnUpdate(const StreamSink* raw);  // write failed: to be written again

  // Runs `task` on the session's queue after every frame accepted so far, with the model (at
  // most max_trajectory_points poses: Reconstructor::Model).
  void PostModel(int64_t max_trajectory_points,
                 std::function<void(const ReconstructionModel& model, int64_t next_index)> task);

  // Marks the session closed, drops frames not yet started and tells the stream, if any.
  void Close(const absl::Status& reason);
  bool closed() const;

  v1::SessionInfo Info(absl::Time now) const;
  // No stream attached since before now - idle.
  bool IdleLongerThan(absl::Time now, absl::Duration idle) const;

 private:
  void Process(const v1::Frame& frame, absl::Time accepted_at);

  const std::string id_;
  const std::string owner_;
  const v1::SessionConfig config_;
  const absl::Time created_;
  std::unique_ptr<Reconstructor> reconstructor_;  // only touched from queue_'s tasks
  std::shared_ptr<SerialQueue> queue_;

  mutable std::mutex mu_;
  std::weak_ptr<StreamSink> sink_ ABSL_GUARDED_BY(mu_);
  const StreamSink* sink_raw_ ABSL_GUARDED_BY(mu_) = nullptr;
  absl::Time idle_since_ ABSL_GUARDED_BY(mu_);
  bool closed_ ABSL_GUARDED_BY(mu_) = false;
  int64_t next_index_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t accepted_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t processed_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t failed_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t delivered_ ABSL_GUARDED_BY(mu_) = 0;
  std::deque<v1::StreamResponse> outbox_ ABSL_GUARDED_BY(mu_);
  bool front_out_ ABSL_GUARDED_BY(mu_) = false;  // outbox_.front() is being written
  const size_t resume_window_;
  std::deque<v1::StreamResponse> written_ ABSL_GUARDED_BY(mu_);  // last resume_window_ written
  LoadMeter* const meter_;                   // may be null
  const std::shared_ptr<SessionLoad> load_;  // may be null
};

// Decodes one frame's bytes (after the header check) into an 8-bit gray or BGR image, as
// io::ReadFrame would read the same file. INVALID_ARGUMENT naming the problem.
absl::StatusOr<cv::Mat> DecodeFrame(const std::string& bytes, int expected_width_px,
                                    int expected_height_px);

}  // namespace haustra::server
