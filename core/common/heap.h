// How glibc's malloc hands freed memory back to the kernel, for the whole process.
//
// The pipelines allocate and free image-sized buffers on every frame (OpenCV's temporaries, the
// lumen's union-find, the flow's resized copies). With glibc's defaults, blocks above the mmap
// threshold (128 KiB at start) are mapped and unmapped on each call, and the free top of the heap
// is trimmed back to the kernel, so the next frame page-faults the same memory in again. In this
// VM dev-roll's median frame at 320 x 320 (`haustra eval`) took 12.3 ms so against 8.4 ms with
// the memory kept, which is why the server keeps freed memory up to a bound and trims it
// explicitly when sessions close.
#pragma once

namespace haustra {

// The default of haustra-server's --malloc-retain-mib and of `haustra eval`'s: freed heap memory
// kept for reuse, MiB.
inline constexpr int kDefaultMallocRetainMib = 64;

// Keeps up to retain_mib MiB of freed heap memory for reuse instead of handing it back to the
// kernel: mallopt M_TRIM_THRESHOLD to that many bytes and M_MMAP_THRESHOLD to the same, capped
// at glibc's upper bound of 32 MiB (so image-sized blocks come from the heap, not from mmap).
// Process-wide; call once from main. retain_mib <= 0 leaves glibc's defaults. Returns false when
// glibc refused a setting.
bool RetainFreedHeap(int retain_mib);

}  // namespace haustra
