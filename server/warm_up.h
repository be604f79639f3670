// The server's warm-up: before it reports SERVING, the default pipeline runs over a few frames
// of the built-in phantom on as many threads as there are workers. The pipeline's code pages,
// one heap arena per worker and OpenCV's per-thread state are then in place: the first
// session's first frames do not pay for them, and the idle server's resident set is the one it
// comes back to after its sessions close (memory that sessions took and gave back is told
// apart from memory the process needs once).
#pragma once

#include <string>

#include "absl/status/statusor.h"
#include "server/service.h"

namespace haustra::server {

struct WarmUpReport {
  int frames = 0;        // frames processed, over all threads
  int posed = 0;         // of those, frames that got a pose
  double seconds = 0.0;  // wall time of the whole warm-up
};

// Runs `frames` frames (>= 2) of the phantom's first motion at 320 x 320 through a fresh
// reconstructor from `factory` (pipeline `pipeline`, default options, the phantom's light) on
// each of `threads` (>= 1) threads at once. The frames are rendered once, before the threads
// start, and encoded as clients send them (PNG and JPEG in turn); each thread decodes them with
// the server's DecodeFrame. An error when a reconstructor cannot be made or a frame fails.
absl::StatusOr<WarmUpReport> WarmUp(const ReconstructorFactory& factory, const std::string& pipeline,
                                    int threads, int frames);

}  // namespace haustra::server
