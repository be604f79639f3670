// The network commands of the `haustra` CLI (replay, bench, health): arguments as plain values
// and the functions that run them. No gRPC in this header, so the CLI11 command files stay light.
#pragma once

#include <string>

#include "client/credentials.h"

namespace haustra::client {

struct ReplayArgs {
  std::string source;       // sequence folder, video file or image glob
  std::string server = "127.0.0.1:50051";
  std::string out;          // output folder; empty = no files
  double fps = 0.0;         // pacing; 0 = as fast as the server takes frames
  std::string camera;       // camera.yaml, required for video and glob sources
  std::string pipeline;     // empty = the server's default
  std::string depth_model;  // empty = the pipeline's default
  std::string label;        // session label (never logged by the server)
  bool quiet = false;       // no progress bar
  int reconnects = 5;       // resume a dropped stream this many times at most (0 = never)
  bool no_reopen = false;   // a resume that finds the session gone stops instead of reopening
  ClientSecurityOptions security;
};

struct BenchArgs {
  std::string server = "127.0.0.1:50051";
  int sessions = 1;
  double fps = 5.0;
  int frames = 50;
  std::string sequence;     // phantom sequence folder; empty = render one (320 x 320)
  int width_px = 320;       // of the rendered phantom
  int height_px = 320;
  std::string pipeline;
  // Session start times: "spread" = evenly over one frame interval (session s starts s / (N fps)
  // seconds in), as independent capsules are; "aligned" = all at once, so every session's frame
  // arrives in the same instant (the worst case: bursts of N frames).
  std::string phase = "spread";
  // After rendering the phantom (no `sequence`), wait this long before the sessions open, s >= 0:
  // the server's admission counts the CPU other processes used over its last sampling intervals
  // (2.5 s each by default), and on the server's machine the render is such a process (it
  // halved the sessions admitted). 0 = open at once.
  double settle_s = 6.0;
  ClientSecurityOptions security;
};

struct HealthArgs {
  std::string server = "127.0.0.1:50051";
  std::string service;      // "" = the whole server
  double timeout_s = 5.0;
  ClientSecurityOptions security;
};

// Each returns the process exit code and prints its own report / errors.
int RunReplay(const ReplayArgs& args);
int RunBench(const BenchArgs& args);
int RunHealth(const HealthArgs& args);

}  // namespace haustra::client
