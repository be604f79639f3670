#include "core/io/lumen_csv.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <set>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/io/files.h"

namespace haustra::io {
namespace {

// Column positions of index, u_px, v_px, in_view, ahead_mm (-1 = absent; only ahead_mm may be).
enum Column { kIndex = 0, kU, kV, kInView, kAhead, kColumns };
constexpr std::array<const char*, kColumns> kColumnNames = {"index", "u_px", "v_px", "in_view",
                                                            "ahead_mm"};
using Columns = std::array<int, kColumns>;

absl::Status LineError(const std::string& path, int line_number, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(path, " line ", line_number, ": ", what));
}

absl::StatusOr<Columns> ParseHeader(const std::vector<std::string>& fields,
                                    const std::string& path, int line_number) {
  Columns cols;
  cols.fill(-1);
  for (int i = 0; i < static_cast<int>(fields.size()); ++i) {
    for (int c = 0; c < kColumns; ++c) {
      if (absl::AsciiStrToLower(fields[i]) == kColumnNames[c]) cols[c] = i;
    }
  }
  for (int c = kIndex; c <= kInView; ++c) {
    if (cols[c] < 0) {
      return LineError(path, line_number,
                       absl::StrCat("header lacks the column \"", kColumnNames[c], "\""));
    }
  }
  return cols;
}

absl::StatusOr<LumenTruth> ParseRow(const std::vector<std::string>& f, const Columns& cols,
                                    const std::string& path, int line_number) {
  int needed = 0;
  for (int c : cols) needed = std::max(needed, c + 1);
  if (static_cast<int>(f.size()) < needed) {
    return LineError(path, line_number,
                     absl::StrCat("expected ", needed, " comma-separated fields, got ", f.size()));
  }
  LumenTruth row;
  if (!absl::SimpleAtoi(f[cols[kIndex]], &row.index) || row.index < 0) {
    return LineError(path, line_number, absl::StrCat("bad index \"", f[cols[kIndex]], "\""));
  }
  const std::string& in_view = f[cols[kInView]];
  if (in_view != "0" && in_view != "1") {
    return LineError(path, line_number,
                     absl::StrCat("in_view must be 0 or 1, got \"", in_view, "\""));
  }
  row.in_view = in_view == "1";
  for (int c : {kU, kV}) {
    double value = 0.0;
    if (!internal::ParseDouble(f[cols[c]], &value)) {
      if (row.in_view) {
        return LineError(path, line_number,
                         absl::StrCat("bad ", kColumnNames[c], " \"", f[cols[c]], "\""));
      }
      value = std::nan("");
    }
    row.centre_px[c == kU ? 0 : 1] = value;
  }
  if (cols[kAhead] >= 0 && !internal::ParseDouble(f[cols[kAhead]], &row.ahead_mm)) {
    return LineError(path, line_number, absl::StrCat("bad ahead_mm \"", f[cols[kAhead]], "\""));
  }
  return row;
}

std::string Pixel(double v) { return std::isfinite(v) ? absl::StrFormat("%.2f", v) : "nan"; }

}  // namespace

absl::StatusOr<std::vector<LumenTruth>> ReadLumenCsv(const std::string& path) {
  absl::StatusOr<std::vector<internal::CsvLine>> lines = internal::ReadCsvLines(path);
  if (!lines.ok()) return lines.status();
  Columns cols = {0, 1, 2, 3, 4};
  std::vector<LumenTruth> rows;
  std::set<int> indices;
  bool first = true;
  for (const auto& [line_number, fields] : *lines) {
    if (first) {
      first = false;
      int number;
      if (!absl::SimpleAtoi(fields[0], &number)) {  // a header line
        absl::StatusOr<Columns> header = ParseHeader(fields, path, line_number);
        if (!header.ok()) return header.status();
        cols = *header;
        continue;
      }
    }
    absl::StatusOr<LumenTruth> row = ParseRow(fields, cols, path, line_number);
    if (!row.ok()) return row.status();
    if (!indices.insert(row->index).second) {
      return LineError(path, line_number, absl::StrCat("index ", row->index, " repeated"));
    }
    rows.push_back(*row);
  }
  return rows;
}

absl::Status WriteLumenCsv(const std::string& path, const std::vector<LumenTruth>& rows) {
  std::string out = "index,u_px,v_px,in_view,ahead_mm\n";
  for (const LumenTruth& r : rows) {
    if (r.in_view && !r.centre_px.allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": frame ", r.index, " is in view but its centre is not finite"));
    }
    absl::StrAppend(&out, r.index, ",", Pixel(r.centre_px.x()), ",", Pixel(r.centre_px.y()), ",",
                    r.in_view ? 1 : 0, ",", absl::StrFormat("%.1f", r.ahead_mm), "\n");
  }
  return internal::WriteText(path, out);
}

}  // namespace haustra::io
