// The reactor of one Reconstruction.Stream call (gRPC's callback API). The first request opens
// or resumes a session; later requests carry frames, which go to the session's queue on the
// worker pool; the session's updates come back through StreamSink and are written one at a
// time. Reactions never block: every decision is made in Pump(), under mu_, and the gRPC
// operations it chooses are started after the lock is released.
#pragma once

#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/time/time.h"
#include "haustra/v1/haustra.grpc.pb.h"
#include "server/session.h"

namespace haustra::server {

class ReconstructionService;

// Kept alive by self_ from Start until OnDone; the session and the workers hold weak
// references, so a late notification never touches a freed reactor. Create with make_shared
// and call Start() before handing the reactor to gRPC.
class StreamReactor final : public grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>,
                            public StreamSink,
                            public std::enable_shared_from_this<StreamReactor> {
 public:
  StreamReactor(ReconstructionService* service, grpc::CallbackServerContext* context)
      : service_(service), context_(context) {}

  // Registers the stream as live, identifies the caller and starts the first read (or finishes
  // at once: UNAUTHENTICATED, or UNAVAILABLE while the server drains).
  void Start();

  void OnReadDone(bool ok) override;
  void OnWriteDone(bool ok) override;
  void OnCancel() override;
  void OnDone() override;

  // StreamSink (from workers and other RPCs, no session lock held).
  void OnUpdateReady() override { Pump(); }
  void OnSessionClosed(const absl::Status& status) override;

  // Shutdown: stop reading; finish UNAVAILABLE once the accepted frames' updates are written.
  void Drain();
  // Finishes DEADLINE_EXCEEDED when no first request has opened or resumed a session within
  // `limit` of the stream's start; true when it did.
  bool TimeOutIfUnopened(absl::Time now, absl::Duration limit);

 private:
  // Handles request_ (the read just completed). Returns the error that ends the stream.
  absl::Status HandleRequest();
  // The first request: `open` (a new session) or `resume` (the session named in metadata).
  absl::Status HandleFirst();
  absl::Status OpenNewSession();
  absl::Status ResumeSession();
  // Makes `session` this stream's session (already attached) and queues the `opened` reply as
  // the stream's first write.
  void QueueOpened(std::shared_ptr<Session> session, bool resumed);

  // Decides and starts the next operations. Never called with mu_ held; never blocks.
  void Pump();
  // Pump's decisions, under mu_. The stream is stopping once a finish status is set or the call
  // is cancelled: nothing more is read or written, only the finish is left.
  bool StoppingLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Takes the next response into current_ (true: write it) ...
  bool TakeNextWriteLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // ... whether to read the next request (flow control: at most max_frames_in_flight undelivered
  // updates) ...
  bool ShouldReadLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // ... and the status to finish with, once nothing is left to write.
  std::optional<grpc::Status> FinishStatusLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  ReconstructionService* const service_;
  grpc::CallbackServerContext* const context_;
  std::shared_ptr<StreamReactor> self_;
  std::string identity_;  // set in Start, read-only after
  absl::Time started_;    // set in Start, read-only after

  v1::StreamRequest request_;  // owned by the one outstanding read

  std::mutex mu_;
  std::shared_ptr<Session> session_ ABSL_GUARDED_BY(mu_);
  std::optional<v1::StreamResponse> pending_opened_ ABSL_GUARDED_BY(mu_);
  v1::StreamResponse current_ ABSL_GUARDED_BY(mu_);  // the one write in flight
  bool current_is_update_ ABSL_GUARDED_BY(mu_) = false;
  bool write_in_flight_ ABSL_GUARDED_BY(mu_) = false;
  bool reading_ ABSL_GUARDED_BY(mu_) = false;
  bool reads_done_ ABSL_GUARDED_BY(mu_) = false;
  bool cancelled_ ABSL_GUARDED_BY(mu_) = false;
  bool draining_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
  // Ends the stream at once (session closed or taken over, timeout, a failed first request).
  std::optional<absl::Status> finish_status_ ABSL_GUARDED_BY(mu_);
  // A bad request after the session was opened: nothing more is read, and the stream ends with
  // it once every accepted frame's update has been written.
  std::optional<absl::Status> request_error_ ABSL_GUARDED_BY(mu_);
  grpc::Status final_status_ ABSL_GUARDED_BY(mu_);
};

}  // namespace haustra::server
