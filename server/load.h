// What the server is asked to do and what it can do: each session's frame rate and cost per
// frame (the worker time its frames take, measured), the latency from a frame's acceptance to
// its update, and the admission of new sessions built on them, so the server refuses what it
// cannot serve in real time instead of letting every session's latency grow.
#pragma once

#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace haustra::server {

struct LoadOptions {
  // Worker threads that run the pipelines (the capacity: one worker-second per second each).
  int workers = 1;
  // Share of the workers' time the admitted sessions may fill, (0, 1]: the rest absorbs bursts
  // and the rate estimates' error, so the admitted sessions' latency stays low. 0.75.
  double target_utilization = 0.75;
  // A session's frame rate before its own is measured (frames / s, > 0): a capsule sends 2-6.
  double assumed_fps = 5.0;
  // A session's rate is its frames accepted over the last rate_window (or since its first
  // frame, when younger, at least 1 s), s > 0.
  absl::Duration rate_window = absl::Seconds(5);
  // A frame's worker time before any is measured, s > 0 (the pipelines take 10-40 ms at
  // 320 x 320 on one core; a cautious start while sessions arrive together).
  double prior_worker_s = 0.05;
  // A new session is refused while sessions are held and the 99th percentile of the latency
  // (acceptance to update) of the last 256 frames done within rate_window, at least 64 of
  // them (fewer: a session's first, slower frames), is above this, ms > 0: the measured cost
  // lags what the admitted sessions really take (other processes on the machine, caches shared
  // by more sessions). 60 ms: under the 100 ms the admitted sessions' p99 must stay within.
  double max_latency_p99_ms = 60.0;
  // A refused client is told to retry (here or elsewhere) after this long.
  absl::Duration retry_after = absl::Seconds(5);
};

// One session's load; thread-safe. Held by the session, registered with the LoadMeter.
class SessionLoad {
 public:
  // prior_worker_s: the cost per frame it starts from (its first frames, the reference ones
  // without flow, are cheaper than the rest: its mean moves from the prior to its frames').
  SessionLoad(int64_t pixels, double prior_worker_s) : pixels_(pixels), cost_s_(prior_worker_s) {}
  int64_t pixels() const { return pixels_; }
  void FrameAccepted(absl::Time now);
  // A frame's worker time and its latency from acceptance to its update being ready.
  void FrameProcessed(absl::Duration worker_time);
  // Frames / s over the window; at least assumed_fps while the session is younger than it.
  double Fps(absl::Time now, const LoadOptions& options) const;
  // Mean worker seconds per frame, exponentially weighted (1/10 the newest), from the prior.
  double CostS() const;

 private:
  const int64_t pixels_;
  mutable std::mutex mu_;
  mutable std::deque<absl::Time> arrivals_ ABSL_GUARDED_BY(mu_);  // within the rate window
  absl::Time first_arrival_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();
  double cost_s_ ABSL_GUARDED_BY(mu_);
};

struct LoadSnapshot {
  int sessions = 0;
  double frames_per_s = 0.0;      // over the sessions
  double worker_ms_per_frame = 0.0;  // mean over the frames of the last window of latencies
  double latency_p99_ms = 0.0;    // acceptance to update ready, last 1,024 frames
  double demand = 0.0;            // worker-seconds per second the sessions ask for
  // min(workers, the cores other processes leave free) x target_utilization.
  double capacity = 0.0;
  // New sessions at assumed_fps of the mean measured frame cost (prior_worker_s before any)
  // that still fit.
  int spare_sessions = 0;
  bool measured = false;          // some frame's cost is known
};

class LoadMeter {
 public:
  explicit LoadMeter(LoadOptions options) : options_(std::move(options)) {}
  const LoadOptions& options() const { return options_; }

  // A session's load, registered without admission (admission control off).
  std::shared_ptr<SessionLoad> AddSession(int64_t pixels);
  // Admit (below) and, when admitted, AddSession, at once: concurrent opens cannot both take
  // the last room.
  absl::StatusOr<std::shared_ptr<SessionLoad>> AdmitSession(int64_t pixels, absl::Time now);
  // A processed frame (done at `at`): its worker time and latency, for the snapshot and the
  // latency test of admission.
  void FrameDone(int64_t pixels, absl::Duration worker_time, absl::Duration latency, absl::Time at);
  // OK when the recent latency is within max_latency_p99_ms and a new session of `pixels` at
  // assumed_fps fits beside the admitted ones (its cost per frame: the admitted sessions' of
  // its size, else of other sizes scaled by the square root of the pixel ratio, else the
  // recent frames', else prior_worker_s); else RESOURCE_EXHAUSTED saying why and when to retry.
  absl::Status Admit(int64_t pixels, absl::Time now) const;
  LoadSnapshot Snapshot(absl::Time now) const;
  // The cores that other processes on the machine left free lately (>= 0): the capacity counts
  // no more workers than that. Until set, every worker counts.
  void SetFreeCores(double cores);

 private:
  double CapacityLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Worker-seconds per second of the live sessions; drops the freed ones.
  double DemandLocked(absl::Time now, int* sessions, double* fps) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status AdmitLocked(int64_t pixels, absl::Time now) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  std::shared_ptr<SessionLoad> AddSessionLocked(int64_t pixels) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  double CostEstimateLocked(int64_t pixels) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // 0 when fewer than 64 frames were done within rate_window of now.
  double RecentLatencyP99MsLocked(absl::Time now) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const LoadOptions options_;
  mutable std::mutex mu_;
  mutable std::vector<std::weak_ptr<SessionLoad>> sessions_ ABSL_GUARDED_BY(mu_);
  // The last frames' (pixels, worker seconds, latency seconds).
  struct Done {
    int64_t pixels;
    double worker_s;
    double latency_s;
    absl::Time at;
  };
  std::deque<Done> done_ ABSL_GUARDED_BY(mu_);
  std::optional<double> free_cores_ ABSL_GUARDED_BY(mu_);
};

}  // namespace haustra::server
