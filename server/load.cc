#include "server/load.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_format.h"

namespace haustra::server {

namespace {
constexpr size_t kLatencyWindow = 1024;
constexpr double kCostWeight = 0.1;  // of the newest frame in a session's mean cost
}  // namespace

void SessionLoad::FrameAccepted(absl::Time now) {
  std::lock_guard<std::mutex> lock(mu_);
  if (first_arrival_ == absl::InfinitePast()) first_arrival_ = now;
  arrivals_.push_back(now);
  // Bounded: the window's frames at any rate a session could send (the oldest matter least).
  while (arrivals_.size() > 4096) arrivals_.pop_front();
}

void SessionLoad::FrameProcessed(absl::Duration worker_time) {
  std::lock_guard<std::mutex> lock(mu_);
  const double s = absl::ToDoubleSeconds(worker_time);
  cost_s_ = processed_ == 0 ? s : (1.0 - kCostWeight) * cost_s_ + kCostWeight * s;
  ++processed_;
}

double SessionLoad::Fps(absl::Time now, const LoadOptions& options) const {
  std::lock_guard<std::mutex> lock(mu_);
  while (!arrivals_.empty() && now - arrivals_.front() > options.rate_window) arrivals_.pop_front();
  if (first_arrival_ == absl::InfinitePast()) return options.assumed_fps;
  const absl::Duration span =
      std::max(absl::Seconds(1), std::min(options.rate_window, now - first_arrival_));
  return static_cast<double>(arrivals_.size()) / absl::ToDoubleSeconds(span);
}

double SessionLoad::CostS() const {
  std::lock_guard<std::mutex> lock(mu_);
  return cost_s_;
}

std::shared_ptr<SessionLoad> LoadMeter::AddSession(int64_t pixels) {
  auto load = std::make_shared<SessionLoad>(pixels);
  std::lock_guard<std::mutex> lock(mu_);
  sessions_.push_back(load);
  return load;
}

void LoadMeter::FrameDone(int64_t pixels, absl::Duration worker_time, absl::Duration latency) {
  std::lock_guard<std::mutex> lock(mu_);
  done_.push_back({pixels, absl::ToDoubleSeconds(worker_time), absl::ToDoubleSeconds(latency)});
  while (done_.size() > kLatencyWindow) done_.pop_front();
}

double LoadMeter::CostEstimateLocked(int64_t pixels) const {
  double same_s = 0.0, all_s = 0.0, all_pixels = 0.0;
  int same = 0;
  for (const Done& d : done_) {
    if (d.pixels == pixels) {
      same_s += d.worker_s;
      ++same;
    }
    all_s += d.worker_s;
    all_pixels += static_cast<double>(d.pixels);
  }
  if (same > 0) return same_s / same;
  if (done_.empty() || !(all_pixels > 0.0)) return options_.prior_worker_s;
  const double n = static_cast<double>(done_.size());
  // The pipelines work on reduced images: the cost grows slower than the pixels.
  return all_s / n * std::sqrt(static_cast<double>(pixels) / (all_pixels / n));
}

double LoadMeter::DemandLocked(absl::Time now, int* sessions, double* fps) const {
  double demand = 0.0;
  *sessions = 0;
  *fps = 0.0;
  auto live = sessions_.begin();
  for (auto it = sessions_.begin(); it != sessions_.end(); ++it) {
    std::shared_ptr<SessionLoad> s = it->lock();
    if (!s) continue;
    *live++ = *it;
    ++*sessions;
    const double f = s->Fps(now, options_);
    const double cost = s->CostS() > 0.0 ? s->CostS() : CostEstimateLocked(s->pixels());
    *fps += f;
    demand += f * cost;
  }
  sessions_.erase(live, sessions_.end());
  return demand;
}

absl::Status LoadMeter::Admit(int64_t pixels, absl::Time now) const {
  std::lock_guard<std::mutex> lock(mu_);
  int sessions = 0;
  double fps = 0.0;
  const double demand = DemandLocked(now, &sessions, &fps);
  const double capacity = options_.workers * options_.target_utilization;
  const double added = options_.assumed_fps * CostEstimateLocked(pixels);
  if (demand + added <= capacity) return absl::OkStatus();
  return absl::ResourceExhaustedError(absl::StrFormat(
      "the server is at capacity: its %d sessions (%.1f frames/s) take %.2f of the %.2f "
      "worker-seconds per second it admits, and a new session at %.0f frames/s would take %.2f "
      "more; open the session on another replica (with a new session id), or retry here after "
      "%.0f s",
      sessions, fps, demand, capacity, options_.assumed_fps, added,
      absl::ToDoubleSeconds(options_.retry_after)));
}

LoadSnapshot LoadMeter::Snapshot(absl::Time now) const {
  std::lock_guard<std::mutex> lock(mu_);
  LoadSnapshot out;
  out.demand = DemandLocked(now, &out.sessions, &out.frames_per_s);
  out.capacity = options_.workers * options_.target_utilization;
  if (done_.empty()) {
    const double per_session = options_.assumed_fps * options_.prior_worker_s;
    out.spare_sessions = std::max(0, static_cast<int>(std::floor((out.capacity - out.demand) / per_session)));
    return out;
  }
  out.measured = true;
  std::vector<double> latency;
  double worker_s = 0.0;
  for (const Done& d : done_) {
    latency.push_back(d.latency_s);
    worker_s += d.worker_s;
  }
  out.worker_ms_per_frame = 1000.0 * worker_s / static_cast<double>(done_.size());
  const size_t k = std::min(latency.size() - 1,
                            static_cast<size_t>(std::ceil(0.99 * static_cast<double>(latency.size()))) - 1);
  std::nth_element(latency.begin(), latency.begin() + static_cast<std::ptrdiff_t>(k), latency.end());
  out.latency_p99_ms = 1000.0 * latency[k];
  const double per_session =
      options_.assumed_fps * worker_s / static_cast<double>(done_.size());  // mean frame size
  out.spare_sessions =
      per_session > 0.0 ? std::max(0, static_cast<int>(std::floor((out.capacity - out.demand) / per_session))) : 0;
  return out;
}

}  // namespace haustra::server
