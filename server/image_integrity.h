// Checks that an encoded image is whole before it is decoded, so that a truncated or corrupt
// frame is refused with a reason instead of being decoded into a partly grey image (and
// instead of the codec printing its own warnings on the server's stderr).
#pragma once

#include <string_view>

#include "absl/status/status.h"
#include "server/image_header.h"

namespace haustra::server {

// PNG: every chunk lies inside the bytes and its CRC matches, an IDAT is present and the image
// ends with IEND. JPEG: libjpeg reads every scan's entropy-coded data (no IDCT, no colour
// conversion) and reports no error and no warning (premature end, corrupt data, extraneous
// bytes); its messages are kept, never printed. INVALID_ARGUMENT naming what is wrong.
absl::Status CheckImageIntegrity(std::string_view bytes, ImageHeader::Format format);

}  // namespace haustra::server
