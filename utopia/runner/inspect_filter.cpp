#include "utopia/runner/inspect_filter.h"

#include <algorithm>
#include <cctype>
#include <numeric>

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include "envs/env.h"
#include "utopia/algos/model_based/model_based.h"
#include "utopia/core/errors.h"

namespace utopia::runner {

namespace {

// A task feature's kind of entity: its name up to the first '_', without the unit's
// number ("enemy3_dx" -> "enemy", "own_health" -> "own", "time" -> "time").
std::string entity_kind(const std::string& feature) {
  std::string kind = feature.substr(0, feature.find('_'));
  while (kind.size() > 1 && std::isdigit(static_cast<unsigned char>(kind.back()))) kind.pop_back();
  return kind;
}

// The split's own test applied to whole sets of features: the guidance predictors' errors
// against the real targets with each set dropped to its mean (nothing; everything; each
// feature group; each kind of task entity; the split's y and z parts as it weighs them).
nlohmann::json drop_test(modules::GuidanceModelImpl& guidance, const modules::GuidanceBatch& batch,
                         const torch::Tensor& split,
                         const std::vector<envs::ObsFeatureGroup>& groups,
                         const std::vector<std::string>& feature_names) {
  const auto obs_dim = static_cast<int64_t>(feature_names.size());
  std::vector<std::pair<std::string, std::vector<int64_t>>> sets = {{"nothing", {}}};
  std::vector<int64_t> all(static_cast<size_t>(obs_dim));
  std::iota(all.begin(), all.end(), int64_t{0});
  sets.emplace_back("everything", all);
  for (const auto& g : groups) sets.emplace_back(g.name, g.features);
  std::vector<std::pair<std::string, std::vector<int64_t>>> kinds;
  for (const auto& g : groups) {
    if (g.name != "task") continue;
    for (int64_t f : g.features) {
      const std::string kind = "task: " + entity_kind(feature_names[static_cast<size_t>(f)]);
      auto it =
          std::find_if(kinds.begin(), kinds.end(), [&](const auto& k) { return k.first == kind; });
      if (it == kinds.end()) it = kinds.insert(kinds.end(), {kind, {}});
      it->second.push_back(f);
    }
  }
  if (kinds.size() > 1) sets.insert(sets.end(), kinds.begin(), kinds.end());

  // `features`: how many features the set drops, its weights summed (mean over agents).
  const auto row = [&](const std::string& name, const torch::Tensor& keep) {
    const modules::PredictorErrors e = guidance.errors_with(batch, keep);
    const double features = (1 - keep).sum(-1).mean().item<double>();
    return nlohmann::json{
        {"dropped", name},    {"features", features}, {"transition", e.transition},
        {"reward", e.reward}, {"value", e.value},     {"rows", e.rows}};
  };
  nlohmann::json out = {{"split_test", guidance.options().split_test == modules::SplitTest::held_out
                                           ? "held_out"
                                           : "divergence"}};
  for (const auto& [name, features] : sets) {
    auto keep = torch::ones({obs_dim});
    if (!features.empty()) keep.index_fill_(0, torch::tensor(features, torch::kInt64), 0.0);
    out["sets"].push_back(row(name, keep));
  }
  // [N, O] per agent, as the split's y and z tests drop them
  out["sets"].push_back(row("split: y", split.select(2, 0) + split.select(2, 2)));
  out["sets"].push_back(row("split: z", split.select(2, 0) + split.select(2, 1)));
  return out;
}

}  // namespace

nlohmann::json inspect_filter(algos::Algorithm& trained, const envs::EnvSpec& spec,
                              const InspectFilterOptions& o) {
  auto* model_based = dynamic_cast<algos::ModelBased*>(&trained);
  if (!model_based)
    throw UserError(
        "inspect-filter needs a model-based run (utopia, dreamer_ma), which has a purifier.");
  algos::ModelBased& algorithm = *model_based;
  if (algorithm.replay_size() == 0)
    throw UserError("inspect-filter: the run's replay buffer is empty; train it first.");
  torch::NoGradGuard no_grad;
  const std::vector<envs::ObsFeatureGroup> groups = envs::obs_feature_groups(spec);
  auto [x0, context] = algorithm.replay_rows(o.episodes);
  const auto& mo = algorithm.options();
  std::vector<int64_t> froms = o.purify_from;
  if (froms.empty()) froms.push_back(mo.diffusion.purify_from);
  for (int64_t from : froms)
    if (from < 1 || from > mo.diffusion.steps)
      throw UserError("inspect-filter: --purify-from must be in 1.." +
                      std::to_string(mo.diffusion.steps) + ", got " + std::to_string(from));
  std::vector<double> scales = o.scales;
  if (scales.empty()) scales.push_back(algorithm.purifier().guidance_scale());
  std::vector<double> powers = o.purity_powers;
  if (powers.empty()) powers.push_back(algorithm.purifier().purity_power());
  for (double power : powers)
    if (power < 1.0 || power > algos::kMaxPurityPower)
      throw UserError(fmt::format("inspect-filter: --purity-power must be in 1..{:g}, got {:g}",
                                  algos::kMaxPurityPower, power));
  const bool exact = o.step.empty() ? algorithm.purifier().exact_guidance() : o.step == "exact";
  std::vector<algos::PurifySettings> sweep;  // purify_from outer, then scale, power inner
  for (int64_t from : froms)
    for (double scale : scales)
      for (double power : powers) {
        algos::PurifySettings settings;
        settings.purify_from = from;
        settings.scale = scale;
        settings.exact = exact;
        settings.purity_power = power;
        sweep.push_back(settings);
      }
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
  auto permutation = torch::randperm(x0.size(0), gen, torch::kInt64);
  std::vector<std::string> feature_names;
  for (int64_t f = 0; f < spec.obs_dim; ++f)
    feature_names.push_back(static_cast<size_t>(f) < spec.obs_features.size()
                                ? spec.obs_features[static_cast<size_t>(f)]
                                : "f" + std::to_string(f));

  // Each group's inputs resampled across rows, and the mean |change| of each of its
  // features over rows and agents: the same for every swept setting.
  struct Resampled {
    torch::Tensor index, x0;
    std::vector<double> input_change;
  };
  const auto per_feature = [](const torch::Tensor& change, const torch::Tensor& index) {
    auto mean = change.index_select(2, index).abs().mean(std::vector<int64_t>{0, 1});
    mean = mean.to(torch::kFloat64).contiguous();
    return std::vector<double>(mean.data_ptr<double>(), mean.data_ptr<double>() + mean.numel());
  };
  std::vector<Resampled> resampled;
  for (const auto& g : groups) {
    Resampled r;
    r.index = torch::tensor(g.features, torch::kInt64);
    r.x0 = x0.clone();
    r.x0.index_copy_(2, r.index, x0.index_select(0, permutation).index_select(2, r.index));
    r.input_change = per_feature(r.x0 - x0, r.index);
    resampled.push_back(std::move(r));
  }

  nlohmann::json report;
  report["purifier"] = algos::to_string(mo.purifier);
  report["features"] = feature_names;
  for (const auto& g : groups)
    report["groups"].push_back({{"name", g.name}, {"features", g.features}});
  for (const algos::PurifySettings& settings : sweep) {
    nlohmann::json entry = {{"purify_from", settings.purify_from},
                            {"scale", settings.scale},
                            {"purity_power", settings.purity_power},
                            {"step", exact ? "exact" : "first_order"}};
    auto g0 = gen.clone();
    auto base = algorithm.purifier().purify(x0, context, g0, settings);
    for (size_t k = 0; k < groups.size(); ++k) {
      const envs::ObsFeatureGroup& g = groups[k];
      const Resampled& r = resampled[k];
      auto g1 = gen.clone();
      auto out = algorithm.purifier().purify(r.x0, context, g1, settings);
      const std::vector<double> output_change = per_feature(out - base, r.index);
      double input_total = 0, output_total = 0;
      for (size_t i = 0; i < g.features.size(); ++i) {
        input_total += r.input_change[i];
        output_total += output_change[i];
        // The same ratio feature by feature (null for a feature the rows never vary):
        // which of a group's features the filter keeps, e.g. one of several task features
        // that say the same thing.
        entry["feature_sensitivity"][feature_names[static_cast<size_t>(g.features[i])]] =
            r.input_change[i] > 0 ? nlohmann::json(output_change[i] / r.input_change[i])
                                  : nlohmann::json(nullptr);
      }
      entry["sensitivity"][g.name] = input_total > 0 ? output_total / input_total : 0.0;
    }
    report["sweep"].push_back(entry);
  }
  auto split = algorithm.purifier().split_weights();
  if (split.defined())
    for (int64_t f = 0; f < spec.obs_dim; ++f)
      report["split"][feature_names[static_cast<size_t>(f)]] = {split[0][f][0].item<double>(),
                                                                split[0][f][1].item<double>(),
                                                                split[0][f][2].item<double>()};
  if (modules::GuidanceModelImpl* guidance = algorithm.purifier().guidance_model())
    report["drop_test"] = drop_test(*guidance, algorithm.replay_guidance_batch(o.episodes), split,
                                    groups, feature_names);
  return report;
}

}  // namespace utopia::runner
