// The two forms of an EvalReport (metrics.h): the paper-style text tables and JSON.
#pragma once

#include <string>

#include "core/eval/metrics.h"

namespace haustra::eval {

// Plain-text tables in the layout of Xu et al.: Table I/III per fold (depth and circumference,
// GT vs reconstructed, absolute difference, % error, MAD), Table II (ref_from_last motion),
// followed by the trajectory and dense-depth figures (each states its alignment and scale) and
// the front end and coverage table (lumen, posed, fold recall / precision, end point, frame time)
// and the pose confidence's rank correlations with the poses' errors, the scale per reference.
std::string FormatPaperTables(const EvalReport& report);

// The whole report as JSON (nlohmann_json, indented by 2), keys named as the struct fields.
std::string ReportToJson(const EvalReport& report);

}  // namespace haustra::eval
