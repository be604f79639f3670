#include "core/common/heap.h"

#include <malloc.h>

#include <cstdlib>
#include <cstring>

#include <gtest/gtest.h>

namespace haustra {
namespace {

// An image-sized block (24 MiB: above glibc's default mmap threshold, however far its dynamic
// threshold has risen in this process, and below the 32 MiB cap) comes from the heap, and once
// freed stays there for the next frame instead of going back to the kernel.
TEST(RetainFreedHeap, KeepsAFreedImageSizedBlockForReuse) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "AddressSanitizer's allocator stands in for glibc's malloc";
#endif
  ASSERT_TRUE(RetainFreedHeap(kDefaultMallocRetainMib));
  constexpr size_t kBytes = size_t{24} << 20;
  const struct mallinfo2 before = mallinfo2();
  void* block = std::malloc(kBytes);
  ASSERT_NE(block, nullptr);
  std::memset(block, 1, kBytes);
  const struct mallinfo2 held = mallinfo2();
  EXPECT_EQ(held.hblkhd, before.hblkhd) << "the block was mapped, not taken from the heap";
  std::free(block);
  const struct mallinfo2 after = mallinfo2();
  EXPECT_GE(after.fordblks, kBytes) << "the freed block went back to the kernel";
}

TEST(RetainFreedHeap, ZeroLeavesGlibcsDefaults) { EXPECT_TRUE(RetainFreedHeap(0)); }

}  // namespace
}  // namespace haustra
