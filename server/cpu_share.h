// The machine's processor time used by other processes: what admission control must leave to
// them. A CPU-bound process beside the server takes a core that the workers' measured frame
// cost does not show until their frames slow down, after the sessions were admitted.
#pragma once

#include <optional>
#include <string_view>

namespace haustra::server {

// Busy and total jiffies of the machine (the "cpu" line of /proc/stat: busy = all but idle and
// iowait) and the process's own (utime + stime of /proc/self/stat), at one instant.
struct CpuTimes {
  double machine_busy_ticks = 0.0;
  double machine_total_ticks = 0.0;
  double self_ticks = 0.0;
};

// Parses the first "cpu " line of /proc/stat's text; nullopt when it is not there.
std::optional<CpuTimes> ParseMachineTimes(std::string_view proc_stat);
// Parses utime + stime (fields 14 and 15) of /proc/self/stat's text; nullopt when malformed.
std::optional<double> ParseSelfTicks(std::string_view proc_self_stat);

// Cores that other processes used between two samples: (machine busy - own) / elapsed, in
// cores (the machine's total jiffies over the interval divided by `cores` give the elapsed
// ticks per core). 0 when the interval is empty.
double OtherProcessesCores(const CpuTimes& before, const CpuTimes& after, int cores);

// Samples /proc on each call; returns the online cores less those other processes used since
// the previous call (nullopt on the first call or where /proc cannot be read). Not thread-safe:
// one caller (the reaper).
class OtherCpuMeter {
 public:
  std::optional<double> FreeCores();

 private:
  std::optional<CpuTimes> last_;
};

}  // namespace haustra::server
