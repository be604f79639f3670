// folds.json (../shared/docs/sequence-format.md): fold rings, ground truth (gt/folds.json) or a
// reconstruction's (with "scale" and per fold "first_frame" / "last_frame").
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/io/sequence.h"

namespace haustra::io {

// Top-level units ("mm" if present), frame (default "world"), scale ("metric" | "relative",
// default "metric"), folds[] with points_world (required), id (-> FoldRing::label, default: the
// position), circumference_mm (default: PolylineLength(points, closed)), closed (default true),
// first_frame, last_frame (default -1 = unknown), observations (default 0 = unknown) and
// confidence (in [0, 1]; default -1 = unknown): a reconstruction's keys beside
// sequence-format.md's.
absl::StatusOr<FoldSet> ReadFoldsJson(const std::string& path);
// Writes every key above; first_frame / last_frame, observations and confidence only when
// known. Fails on a non-finite point.
absl::Status WriteFoldsJson(const std::string& path, const FoldSet& folds);

}  // namespace haustra::io
