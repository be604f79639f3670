#include "server/load.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_format.h"

namespace haustra::server {

namespace {
constexpr size_t kLatencyWindow = 1024;
constexpr size_t kAdmissionLatencyFrames = 256;
constexpr size_t kMinAdmissionLatencyFrames = 64;
constexpr double kCostWeight = 0.1;  // of the newest frame in a session's mean cost

// The 99th percentile (the ceil(0.99 n)-th smallest); values not empty.
double Quantile99(std::vector<double> values) {
  const size_t k = std::min(values.size() - 1,
                            static_cast<size_t>(std::ceil(0.99 * static_cast<double>(values.size()))) - 1);
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k), values.end());
  return values[k];
}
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
  cost_s_ = (1.0 - kCostWeight) * cost_s_ + kCostWeight * absl::ToDoubleSeconds(worker_time);
}

double SessionLoad::Fps(absl::Time now, const LoadOptions& options) const {
  std::lock_guard<std::mutex> lock(mu_);
  while (!arrivals_.empty() && now - arrivals_.front() > options.rate_window) arrivals_.pop_front();
  if (first_arrival_ == absl::InfinitePast()) return options.assumed_fps;
  const absl::Duration age = now - first_arrival_;
  const absl::Duration span = std::max(absl::Seconds(1), std::min(options.rate_window, age));
  const double fps = static_cast<double>(arrivals_.size()) / absl::ToDoubleSeconds(span);
  // Younger than the window, its rate is not known yet: at least the assumed one.
  return age < options.rate_window ? std::max(fps, options.assumed_fps) : fps;
}

double SessionLoad::CostS() const {
  std::lock_guard<std::mutex> lock(mu_);
  return cost_s_;
}

std::shared_ptr<SessionLoad> LoadMeter::AddSession(int64_t pixels) {
  std::lock_guard<std::mutex> lock(mu_);
  return AddSessionLocked(pixels);
}

std::shared_ptr<SessionLoad> LoadMeter::AddSessionLocked(int64_t pixels) {
  auto load = std::make_shared<SessionLoad>(pixels, options_.prior_worker_s);
  sessions_.push_back(load);
  return load;
}

absl::StatusOr<std::shared_ptr<SessionLoad>> LoadMeter::AdmitSession(int64_t pixels,
                                                                     absl::Time now) {
  std::lock_guard<std::mutex> lock(mu_);
  if (absl::Status s = AdmitLocked(pixels, now); !s.ok()) return s;
  return AddSessionLocked(pixels);
}

void LoadMeter::FrameDone(int64_t pixels, absl::Duration worker_time, absl::Duration latency,
                          absl::Time at) {
  std::lock_guard<std::mutex> lock(mu_);
  done_.push_back({pixels, absl::ToDoubleSeconds(worker_time), absl::ToDoubleSeconds(latency), at});
  while (done_.size() > kLatencyWindow) done_.pop_front();
}

double LoadMeter::CostEstimateLocked(int64_t pixels) const {
  // The pipelines work on reduced images: the cost grows slower than the pixels.
  const auto scaled = [pixels](double cost_s, double at_pixels) {
    return at_pixels > 0.0 ? cost_s * std::sqrt(static_cast<double>(pixels) / at_pixels) : cost_s;
  };
  double same_s = 0.0, all_s = 0.0, all_pixels = 0.0;
  int same = 0, all = 0;
  for (const std::weak_ptr<SessionLoad>& weak : sessions_) {
    std::shared_ptr<SessionLoad> s = weak.lock();
    if (!s) continue;
    if (s->pixels() == pixels) {
      same_s += s->CostS();
      ++same;
    }
    all_s += s->CostS();
    all_pixels += static_cast<double>(s->pixels());
    ++all;
  }
  if (same > 0) return same_s / same;
  if (all > 0) return scaled(all_s / all, all_pixels / all);
  if (done_.empty()) return options_.prior_worker_s;
  double done_s = 0.0, done_pixels = 0.0;
  for (const Done& d : done_) {
    done_s += d.worker_s;
    done_pixels += static_cast<double>(d.pixels);
  }
  const double n = static_cast<double>(done_.size());
  return scaled(done_s / n, done_pixels / n);
}

double LoadMeter::RecentLatencyP99MsLocked(absl::Time now) const {
  std::vector<double> latency;
  const size_t from = done_.size() > kAdmissionLatencyFrames ? done_.size() - kAdmissionLatencyFrames : 0;
  for (size_t i = from; i < done_.size(); ++i) {
    if (now - done_[i].at <= options_.rate_window) latency.push_back(done_[i].latency_s);
  }
  return latency.size() < kMinAdmissionLatencyFrames ? 0.0 : 1000.0 * Quantile99(std::move(latency));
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
    *fps += f;
    demand += f * s->CostS();  // from prior_worker_s until its frames are measured
  }
  sessions_.erase(live, sessions_.end());
  return demand;
}

absl::Status LoadMeter::Admit(int64_t pixels, absl::Time now) const {
  std::lock_guard<std::mutex> lock(mu_);
  return AdmitLocked(pixels, now);
}

absl::Status LoadMeter::AdmitLocked(int64_t pixels, absl::Time now) const {
  int sessions = 0;
  double fps = 0.0;
  const double demand = DemandLocked(now, &sessions, &fps);
  const double p99_ms = sessions > 0 ? RecentLatencyP99MsLocked(now) : 0.0;
  if (p99_ms > options_.max_latency_p99_ms) {
    return absl::ResourceExhaustedError(absl::StrFormat(
        "the server is at capacity: its %d sessions' frames take %.0f ms from acceptance to "
        "update (99th percentile of the last frames), over the %.0f ms it admits new sessions at; "
        "open the session on another replica (with a new session id), or retry here after %.0f s",
        sessions, p99_ms, options_.max_latency_p99_ms, absl::ToDoubleSeconds(options_.retry_after)));
  }
  const double capacity = CapacityLocked();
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

void LoadMeter::SetFreeCores(double cores) {
  std::lock_guard<std::mutex> lock(mu_);
  free_cores_ = std::max(0.0, cores);
}

double LoadMeter::CapacityLocked() const {
  const double workers = free_cores_ ? std::min<double>(options_.workers, *free_cores_) : options_.workers;
  return workers * options_.target_utilization;
}

LoadSnapshot LoadMeter::Snapshot(absl::Time now) const {
  std::lock_guard<std::mutex> lock(mu_);
  LoadSnapshot out;
  out.demand = DemandLocked(now, &out.sessions, &out.frames_per_s);
  out.capacity = CapacityLocked();
  // Sessions of per_session worker-seconds per second that fit beside the demand.
  const auto fitting = [&out](double per_session) {
    return std::max(0, static_cast<int>(std::floor((out.capacity - out.demand) / per_session)));
  };
  if (done_.empty()) {
    out.spare_sessions = fitting(options_.assumed_fps * options_.prior_worker_s);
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
  out.latency_p99_ms = 1000.0 * Quantile99(std::move(latency));
  const double per_session =
      options_.assumed_fps * worker_s / static_cast<double>(done_.size());  // mean frame size
  out.spare_sessions =
      per_session > 0.0 &&
              (out.sessions == 0 || RecentLatencyP99MsLocked(now) <= options_.max_latency_p99_ms)
          ? fitting(per_session)
          : 0;
  return out;
}

}  // namespace haustra::server
