// A logged learning rate under a linear schedule to 0, checked row by row: the updates of
// a metrics row ran at env steps in (previous row, this row], so the row's mean rate lies
// between the schedule's values at the two ends.
#pragma once

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "utopia/core/metrics.h"

namespace utopia::test {

// Returns how many rows logged `key` (NaN or absent: no update in the row).
inline int check_linear_lr_rows(const std::vector<MetricRow>& rows, const std::string& key,
                                double start_lr, double end_env_steps) {
  double previous_steps = 0;
  int checked = 0;
  for (const auto& row : rows) {
    const double steps = row.at("env_steps");
    auto it = row.find(key);
    if (it != row.end() && !std::isnan(it->second)) {
      const double lr = it->second;
      INFO("env steps " << steps << ", " << key << " " << lr);
      REQUIRE(lr <= start_lr * std::max(0.0, 1.0 - previous_steps / end_env_steps) + 1e-12);
      REQUIRE(lr >= start_lr * std::max(0.0, 1.0 - steps / end_env_steps) - 1e-12);
      if (previous_steps >= end_env_steps) REQUIRE(lr == 0.0);
      ++checked;
    }
    previous_steps = steps;
  }
  return checked;
}

}  // namespace utopia::test
