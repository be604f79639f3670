// The server's whole configuration in one struct: defaults here, values from flags and
// HAUSTRA_* environment variables (server/main.cc), checked once at start by Validate().
#pragma once

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "core/common/heap.h"
#include "server/security.h"

namespace haustra::server {

// The shortest interval between a client's keepalive pings that the server accepts, seconds
// (more often, and the server ends the connection with GOAWAY "too_many_pings").
inline constexpr double kMinClientPingIntervalS = 5.0;

struct Limits {
  // Largest request message gRPC accepts (its receive limit), bytes. A frame message over it
  // ends the stream with RESOURCE_EXHAUSTED. 16 MiB holds a 4K PNG.
  int64_t max_message_bytes = 16 << 20;
  // Largest image, read from the PNG IHDR / JPEG SOF header before decoding, px.
  int max_image_width_px = 4096;
  int max_image_height_px = 4096;
  // Sessions held at once, all identities together.
  int max_sessions = 64;
  // Frames of one session between acceptance and delivery of their update. When reached, the
  // server stops reading that stream, so HTTP/2 flow control slows the sender.
  int max_frames_in_flight = 4;
  // A session without a stream is closed and freed after this many seconds.
  double idle_timeout_s = 300.0;
  // Approximate largest GetModel chunk, bytes (well under gRPC's default 4 MiB client limit).
  int64_t model_chunk_bytes = 1 << 20;
  // Updates a session keeps after writing them, re-sent on a resume that says it did not
  // receive them (ResumeSession.last_received_index).
  int resume_window = 32;
  // A stream that has not sent its first request (`open` / `resume`) this many seconds after
  // it started ends with DEADLINE_EXCEEDED, so idle connections do not hold server state.
  // Range (0, 3600].
  double first_message_timeout_s = 10.0;
  // HTTP/2 keepalive: the server pings each connection after this many seconds without
  // traffic, and closes it when the ping is not answered within keepalive_timeout_s, so a peer
  // that vanished (a capsule receiver whose network dropped, a half-open connection) is noticed
  // and its streams end within keepalive_time_s + keepalive_timeout_s. Clients may ping as often
  // as every kMinClientPingIntervalS, with or without a call. Ranges [1, 7200], [1, 600].
  double keepalive_time_s = 5.0;
  double keepalive_timeout_s = 5.0;
  // GetModel sends at most this many trajectory points: beyond, every k-th pose (k the least
  // stride that fits) and the last, so a model stays small however long the session (20,000
  // points: ~3 MB; every pose is in the FrameUpdates). Range [2, 10,000,000].
  int64_t max_model_trajectory_points = 20000;
  // Admission control (server/load.h): a new session is refused with RESOURCE_EXHAUSTED when
  // the admitted sessions' measured demand (frame rate x worker time per frame) plus its own at
  // admission_assumed_fps would pass this share of the workers' time. Range [0, 1]; 0 = off.
  // The rest of the workers' time absorbs bursts and the estimates' error.
  double admission_target_utilization = 0.75;
  // A new session's frame rate before its own is measured, frames / s, (0, 120]: a capsule
  // sends 2-6.
  double admission_assumed_fps = 5.0;
  absl::Status Validate() const;
};

struct ServerConfig {
  // HOST:PORT to listen on. Port 0 picks a free port (logged and printed at start).
  std::string listen_address = "127.0.0.1:50051";
  SecurityConfig security;
  Limits limits;
  // Worker threads that run the pipelines; 0 = one per hardware thread.
  int worker_threads = 0;
  // Threads OpenCV may use inside one pipeline call (cv::setNumThreads, process-wide, applied
  // once at start by main). 1 = each frame runs on its worker thread alone: the workers already
  // keep every core busy with one frame each, and OpenCV's own pool on top of them
  // oversubscribes the cores and wakes its threads for every parallel loop (the variational
  // refinement runs dozens per frame), which made each frame about twice as slow under load
  // (issue 4). 0 = OpenCV's default (one per core, for every call).
  int opencv_threads = 1;
  // Freed heap memory glibc keeps for reuse instead of handing it back to the kernel (mallopt
  // M_TRIM_THRESHOLD and M_MMAP_THRESHOLD, process-wide, applied once at start by main), in MiB.
  // The pipelines allocate and free image-sized buffers every frame; returned to the kernel,
  // they page-fault back in on the next frame, which in this VM cost more than the computation
  // (issue 4). [0, 2047]; 0 = glibc's defaults. RetainFreedHeap (core/common/heap.h) applies it;
  // `haustra eval` does the same, so its frame times are the server's.
  int malloc_retain_mib = kDefaultMallocRetainMib;
  // Heap arenas glibc may spread the process's threads over (mallopt M_ARENA_MAX, process-wide,
  // applied once at start by main), [0, 256]; 0 = one per worker thread. malloc_trim hands back
  // the free pages inside each arena, but the free top of a thread arena only when it passes
  // malloc_retain_mib: with glibc's default of 8 arenas per core each kept its own top after
  // the sessions closed (16 sessions on 2 cores: 115.9 MiB resident with 0 sessions, 56.2 of it
  // anonymous, against 83-85 MiB with one arena per worker; frame rate unchanged).
  int malloc_arenas = 0;
  // Frames of the built-in phantom each worker's pipeline runs at start, before the server
  // listens and reports SERVING (WarmUp), [0, 100]; 0 = none (~0.9 s with 2 workers and 4
  // frames). Warm, the first session's first frames do not pay for the code paths and the
  // per-thread state (frame 1 of a replay 22-24 ms instead of 29-32), and the idle resident set
  // is the one the server comes back to after its sessions close (16 sessions on 2 cores, 10 s
  // after the last: 85.2 -> 86.7 MiB, +1.7 %; from a cold start 62.3 -> 84.5 MiB, +36 %).
  int warm_up_frames = 4;
  // Admission counts only the cores that other processes on the machine leave free (from
  // /proc/stat at each reaper tick: capacity = min(workers, free cores) x the target
  // utilization). false = the workers' whole time, whatever else runs (a machine whose other
  // load is known and small, or tests that must not depend on it).
  bool admission_counts_other_processes = true;
  // On SIGTERM: seconds to finish the frames in flight before remaining streams are cancelled.
  double shutdown_grace_s = 30.0;
  // spdlog level: trace, debug, info, warn, error, critical, off.
  std::string log_level = "info";
  absl::Status Validate() const;
  // worker_threads, or the hardware threads (at least 1) when it is 0.
  int ResolvedWorkerThreads() const;
};

}  // namespace haustra::server
