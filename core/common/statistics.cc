#include "core/common/statistics.h"

#include <algorithm>

namespace haustra {

double Median(std::vector<double> values) {
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  if (values.size() % 2 == 1) return values[mid];
  const double upper = values[mid];
  return 0.5 * (upper + *std::max_element(values.begin(), values.begin() + mid));
}

double WeightedMedian(std::vector<std::pair<double, double>> value_weight) {
  std::sort(value_weight.begin(), value_weight.end());
  double total = 0.0;
  for (const auto& vw : value_weight) total += vw.second;
  double cumulated = 0.0;
  for (const auto& [value, weight] : value_weight) {
    cumulated += weight;
    if (cumulated >= 0.5 * total) return value;
  }
  return value_weight.back().first;
}

}  // namespace haustra
