// What the purifier of a trained model-based run filters out (`utopia inspect-filter`).
// For each feature group (the task's own features, and each noise wrapper's added
// features, grouped by name), resample that group's inputs across replay rows and
// purify both versions with the same sampling noise. The group's relative sensitivity
// is mean |change of the purified observation on the group| / mean |change of its
// input|: near 1 for what the purifier keeps, near 0 for what it filters out.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace utopia::algos {
class Algorithm;
}
namespace utopia::envs {
struct EnvSpec;
}

namespace utopia::runner {

struct InspectFilterOptions {
  int64_t episodes = 64;              // replay episodes whose observations are used
  std::vector<int64_t> purify_from;   // d* values to report (empty: the run's own)
  std::vector<double> scales;         // guidance scales to report (empty: the run's own)
  std::string step;                   // "first_order" | "exact" ("": the run's own)
  std::vector<double> purity_powers;  // powers on the purity weights (empty: the run's own)
  uint64_t seed = 1;                  // sampling noise and the resampling permutation
};

// A JSON report: {"purifier": kind, "features": [name of each observation feature, in
// order], "groups": [{name, features}], "sweep": [{purify_from, scale, purity_power,
// step, sensitivity: {group: value}, feature_sensitivity: {feature: value or null}}],
// "split": {feature: [w_x, w_y, w_z] of agent 0}, "drop_test": {split_test, sets: [{dropped,
// features, transition, reward, value, rows}]} }. The drop test (UTOPIA's guided purifier
// only) is the split's own test on whole sets of features: the guidance predictors' mean
// squared errors against the real targets, on the rows the split is tested on, with a set
// dropped to its mean ("nothing", "everything", each group, each kind of task entity as
// "task: enemy", and the split's y and z parts as it weighs them; `features` counts what a
// set drops, summed over its weights). A feature's sensitivity is measured
// under its group's resampling: mean |change of its purified value| / mean |change of its
// input| over rows and agents (null when its input never changes); a group's is the same
// ratio over all its features.
// Throws UserError when `algorithm` is not model-based.
nlohmann::json inspect_filter(algos::Algorithm& algorithm, const envs::EnvSpec& spec,
                              const InspectFilterOptions& options);

}  // namespace utopia::runner
