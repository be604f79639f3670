// Robust statistics shared by the core.
#pragma once

#include <optional>
#include <utility>
#include <vector>

namespace haustra {

// The median of the values (the mean of the two middle ones for an even count). Needs at least
// one value.
double Median(std::vector<double> values);

// The q-quantile (q in [0, 1]) with linear interpolation between order statistics: sorted
// values v_0 <= ... <= v_{n-1}, position h = q (n - 1), v_floor(h) + (h - floor(h)) (v_ceil(h) -
// v_floor(h)) (numpy's default; q = 0.5 gives the median). Needs at least one value.
double Quantile(std::vector<double> values, double q);

// The weighted median of (value, weight) pairs: the least value at which the cumulated weights
// (in increasing order of value) reach half of their total. Needs at least one pair.
double WeightedMedian(std::vector<std::pair<double, double>> value_weight);

// Spearman's rank correlation of paired values: the Pearson correlation of their ranks, tied
// values sharing their mean rank. nullopt when a and b differ in size, there are fewer than 3
// pairs, or either side is constant (its ranks have no spread).
std::optional<double> SpearmanRho(const std::vector<double>& a, const std::vector<double>& b);

}  // namespace haustra
