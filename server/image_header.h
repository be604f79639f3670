// Reads an encoded image's format and size from its header, without decoding it, so that a
// small message cannot expand into a huge image (a decompression bomb) before limits apply.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

#include "absl/status/statusor.h"

namespace haustra::server {

struct ImageHeader {
  enum class Format { kPng, kJpeg };
  Format format = Format::kPng;
  int width_px = 0;
  int height_px = 0;
};

// PNG: the IHDR chunk that must follow the signature. JPEG: the first SOFn marker (baseline,
// progressive, lossless, arithmetic). INVALID_ARGUMENT for anything else, naming what is wrong.
absl::StatusOr<ImageHeader> ReadImageHeader(std::string_view bytes);

// The big-endian 32-bit number at bytes[at..at+3] (PNG lengths and CRCs); the caller checks
// the bounds.
uint32_t ReadBigEndian32(std::string_view bytes, size_t at);

}  // namespace haustra::server
