#include "server/image_integrity.h"

#include <csetjmp>
#include <cstdint>
#include <cstdio>
#include <string>

#include <jpeglib.h>
#include <zlib.h>

#include "absl/strings/str_cat.h"

namespace haustra::server {
namespace {

absl::Status CheckPng(std::string_view b) {
  size_t at = 8;  // after the signature
  bool idat = false;
  while (at + 12 <= b.size()) {
    const uint32_t length = ReadBigEndian32(b, at);
    const std::string type(b.substr(at + 4, 4));
    if (length > (1u << 31) - 1 || length > b.size() - at - 12) {
      return absl::InvalidArgumentError(absl::StrCat(
          "PNG is truncated: chunk \"", type, "\" at byte ", at, " declares ", length,
          " bytes but the image ends ", b.size() - at - 12, " bytes after its header"));
    }
    const uint32_t crc = static_cast<uint32_t>(
        crc32(crc32(0L, Z_NULL, 0), reinterpret_cast<const Bytef*>(b.data() + at + 4),
              static_cast<uInt>(length + 4)));
    if (crc != ReadBigEndian32(b, at + 8 + length)) {
      return absl::InvalidArgumentError(absl::StrCat("PNG is corrupt: chunk \"", type,
                                                     "\" at byte ", at, " fails its CRC"));
    }
    if (type == "IDAT") idat = true;
    if (type == "IEND") {
      if (!idat) return absl::InvalidArgumentError("PNG has no image data (IDAT)");
      return absl::OkStatus();
    }
    at += 12 + length;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("PNG is truncated: it ends at byte ", b.size(), " without its IEND chunk"));
}

// libjpeg reports errors through error_exit (which must not return: it jumps back) and warnings
// through emit_message(-1). Both are recorded here instead of going to stderr.
struct JpegErrors {
  jpeg_error_mgr mgr;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX];
  bool warned;
};

void JpegErrorExit(j_common_ptr cinfo) {
  JpegErrors* errors = reinterpret_cast<JpegErrors*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, errors->message);
  std::longjmp(errors->jump, 1);
}

void JpegEmitMessage(j_common_ptr cinfo, int msg_level) {
  if (msg_level >= 0) return;  // trace messages
  JpegErrors* errors = reinterpret_cast<JpegErrors*>(cinfo->err);
  if (!errors->warned) (*cinfo->err->format_message)(cinfo, errors->message);
  errors->warned = true;
}

// Plain C data only between setjmp and longjmp (no destructors are skipped).
bool JpegReadsCleanly(std::string_view b, char (&message)[JMSG_LENGTH_MAX]) {
  jpeg_decompress_struct cinfo;
  JpegErrors errors;
  cinfo.err = jpeg_std_error(&errors.mgr);
  errors.mgr.error_exit = JpegErrorExit;
  errors.mgr.emit_message = JpegEmitMessage;
  errors.message[0] = '\0';
  errors.warned = false;
  bool clean = false;
  jpeg_create_decompress(&cinfo);
  if (setjmp(errors.jump) == 0) {
    jpeg_mem_src(&cinfo, reinterpret_cast<const unsigned char*>(b.data()),
                 static_cast<unsigned long>(b.size()));
    jpeg_read_header(&cinfo, TRUE);
    jpeg_read_coefficients(&cinfo);  // every scan's entropy-coded data
    jpeg_finish_decompress(&cinfo);  // up to EOI
    clean = !errors.warned;
  }
  jpeg_destroy_decompress(&cinfo);
  std::snprintf(message, sizeof(message), "%s", errors.message);
  return clean;
}

absl::Status CheckJpeg(std::string_view b) {
  char message[JMSG_LENGTH_MAX];
  if (JpegReadsCleanly(b, message)) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("JPEG is truncated or corrupt: ", message[0] != '\0' ? message : "unknown"));
}

}  // namespace

absl::Status CheckImageIntegrity(std::string_view bytes, ImageHeader::Format format) {
  switch (format) {
    case ImageHeader::Format::kPng: return CheckPng(bytes);
    case ImageHeader::Format::kJpeg: return CheckJpeg(bytes);
  }
  return absl::InvalidArgumentError("unknown image format");
}

}  // namespace haustra::server
