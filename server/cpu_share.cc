#include "server/cpu_share.h"

#include <unistd.h>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace haustra::server {

std::optional<CpuTimes> ParseMachineTimes(std::string_view proc_stat) {
  std::istringstream in{std::string(proc_stat)};
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("cpu ", 0) != 0) continue;
    std::istringstream fields(line.substr(4));
    std::vector<double> v;
    double x = 0.0;
    while (fields >> x) v.push_back(x);
    if (v.size() < 4) return std::nullopt;
    // user nice system idle iowait irq softirq steal guest guest_nice; guest time is already
    // in user and nice.
    const size_t counted = std::min<size_t>(v.size(), 8);
    double total = 0.0;
    for (size_t i = 0; i < counted; ++i) total += v[i];
    const double idle = v[3] + (v.size() > 4 ? v[4] : 0.0);
    return CpuTimes{total - idle, total, 0.0};
  }
  return std::nullopt;
}

std::optional<double> ParseSelfTicks(std::string_view proc_self_stat) {
  // The command (field 2) is in parentheses and may hold spaces: fields count from its ')'.
  const size_t close = proc_self_stat.rfind(')');
  if (close == std::string_view::npos) return std::nullopt;
  std::istringstream fields{std::string(proc_self_stat.substr(close + 1))};
  std::string skipped;
  for (int i = 3; i <= 13; ++i) {  // field 3 (state) .. 13 (cmajflt)
    if (!(fields >> skipped)) return std::nullopt;
  }
  double utime = 0.0, stime = 0.0;
  if (!(fields >> utime >> stime)) return std::nullopt;
  return utime + stime;
}

double OtherProcessesCores(const CpuTimes& before, const CpuTimes& after, int cores) {
  const double elapsed_ticks = (after.machine_total_ticks - before.machine_total_ticks) / std::max(1, cores);
  if (!(elapsed_ticks > 0.0)) return 0.0;
  const double others = (after.machine_busy_ticks - before.machine_busy_ticks) -
                        (after.self_ticks - before.self_ticks);
  return std::max(0.0, others / elapsed_ticks);
}

std::optional<double> OtherCpuMeter::FreeCores() {
  auto read = [](const char* path) {
    std::ifstream f(path);
    std::stringstream s;
    s << f.rdbuf();
    return s.str();
  };
  std::optional<CpuTimes> now = ParseMachineTimes(read("/proc/stat"));
  const std::optional<double> self = ParseSelfTicks(read("/proc/self/stat"));
  if (!now || !self) return std::nullopt;
  now->self_ticks = *self;
  const int cores = static_cast<int>(std::max(1L, sysconf(_SC_NPROCESSORS_ONLN)));
  std::optional<double> out;
  if (last_) out = cores - OtherProcessesCores(*last_, *now, cores);
  last_ = now;
  return out;
}

}  // namespace haustra::server
