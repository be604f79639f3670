#include "server/image_header.h"

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace haustra::server {
namespace {

uint32_t Be16(std::string_view b, size_t at) {
  return (static_cast<uint32_t>(static_cast<uint8_t>(b[at])) << 8) |
         static_cast<uint32_t>(static_cast<uint8_t>(b[at + 1]));
}

absl::StatusOr<ImageHeader> ReadPng(std::string_view b) {
  // Signature (8) + chunk length (4) + "IHDR" (4) + width (4) + height (4).
  if (b.size() < 24 || b.substr(12, 4) != "IHDR") {
    return absl::InvalidArgumentError("PNG without an IHDR chunk after its signature");
  }
  const uint32_t width = ReadBigEndian32(b, 16), height = ReadBigEndian32(b, 20);
  if (width == 0 || height == 0 || width > (1u << 31) - 1 || height > (1u << 31) - 1) {
    return absl::InvalidArgumentError(absl::StrCat("PNG IHDR with an invalid size ", width,
                                                   " x ", height));
  }
  return ImageHeader{ImageHeader::Format::kPng, static_cast<int>(width),
                     static_cast<int>(height)};
}

absl::StatusOr<ImageHeader> ReadJpeg(std::string_view b) {
  size_t at = 2;  // after SOI
  while (at + 4 <= b.size()) {
    if (static_cast<uint8_t>(b[at]) != 0xFF) {
      return absl::InvalidArgumentError(
          absl::StrCat("JPEG marker expected at byte ", at, " before any SOF"));
    }
    const uint8_t marker = static_cast<uint8_t>(b[at + 1]);
    if (marker == 0xFF) {  // fill byte
      ++at;
      continue;
    }
    if (marker == 0xD8 || (marker >= 0xD0 && marker <= 0xD7) || marker == 0x01) {
      at += 2;  // markers without a length
      continue;
    }
    if (marker == 0xD9 || marker == 0xDA) {
      return absl::InvalidArgumentError("JPEG without a frame header (SOF) before its scan");
    }
    const uint32_t length = Be16(b, at + 2);
    if (length < 2) return absl::InvalidArgumentError("JPEG segment with a length below 2");
    const bool is_sof = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 &&
                        marker != 0xCC;
    if (is_sof) {
      // length (2) precision (1) height (2) width (2)
      if (at + 9 > b.size()) return absl::InvalidArgumentError("JPEG SOF segment is truncated");
      const int height = static_cast<int>(Be16(b, at + 5));
      const int width = static_cast<int>(Be16(b, at + 7));
      if (width == 0 || height == 0) {
        return absl::InvalidArgumentError(
            absl::StrCat("JPEG SOF with an unsupported size ", width, " x ", height));
      }
      return ImageHeader{ImageHeader::Format::kJpeg, width, height};
    }
    at += 2 + length;
  }
  return absl::InvalidArgumentError("JPEG is truncated before its frame header (SOF)");
}

}  // namespace

uint32_t ReadBigEndian32(std::string_view b, size_t at) {
  return (static_cast<uint32_t>(static_cast<uint8_t>(b[at])) << 24) |
         (static_cast<uint32_t>(static_cast<uint8_t>(b[at + 1])) << 16) |
         (static_cast<uint32_t>(static_cast<uint8_t>(b[at + 2])) << 8) |
         static_cast<uint32_t>(static_cast<uint8_t>(b[at + 3]));
}

absl::StatusOr<ImageHeader> ReadImageHeader(std::string_view bytes) {
  static constexpr std::string_view kPngSignature("\x89PNG\r\n\x1a\n", 8);
  if (bytes.size() >= 8 && bytes.substr(0, 8) == kPngSignature) return ReadPng(bytes);
  if (bytes.size() >= 3 && static_cast<uint8_t>(bytes[0]) == 0xFF &&
      static_cast<uint8_t>(bytes[1]) == 0xD8) {
    return ReadJpeg(bytes);
  }
  if (bytes.empty()) return absl::InvalidArgumentError("empty image bytes");
  return absl::InvalidArgumentError("image bytes are neither PNG nor JPEG");
}

}  // namespace haustra::server
