#include "core/common/heap.h"

#include <malloc.h>

#include <algorithm>

namespace haustra {

bool RetainFreedHeap(int retain_mib) {
  if (retain_mib <= 0) return true;
  constexpr int kMaxMmapThresholdBytes = 32 * 1024 * 1024;  // glibc DEFAULT_MMAP_THRESHOLD_MAX, 64 bits
  const int bytes = std::min(retain_mib, 2047) * 1024 * 1024;
  const bool mmap_ok = mallopt(M_MMAP_THRESHOLD, std::min(bytes, kMaxMmapThresholdBytes)) == 1;
  const bool trim_ok = mallopt(M_TRIM_THRESHOLD, bytes) == 1;
  return mmap_ok && trim_ok;
}

}  // namespace haustra
