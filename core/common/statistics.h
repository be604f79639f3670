// Robust statistics shared by the core.
#pragma once

#include <utility>
#include <vector>

namespace haustra {

// The median of the values (the mean of the two middle ones for an even count). Needs at least
// one value.
double Median(std::vector<double> values);

// The weighted median of (value, weight) pairs: the least value at which the cumulated weights
// (in increasing order of value) reach half of their total. Needs at least one pair.
double WeightedMedian(std::vector<std::pair<double, double>> value_weight);

}  // namespace haustra
