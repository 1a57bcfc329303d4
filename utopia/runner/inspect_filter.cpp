#include "utopia/runner/inspect_filter.h"

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include "envs/env.h"
#include "utopia/algos/model_based/model_based.h"
#include "utopia/core/errors.h"

namespace utopia::runner {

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
  std::vector<double> scales = o.scales;
  if (scales.empty()) scales.push_back(algorithm.purifier().guidance_scale());
  std::vector<double> powers = o.purity_powers;
  if (powers.empty()) powers.push_back(algorithm.purifier().purity_power());
  for (double power : powers)
    if (power < 1.0 || power > 64.0)
      throw UserError(
          fmt::format("inspect-filter: --purity-power must be in 1..64, got {:g}", power));
  const bool exact = o.step.empty() ? algorithm.purifier().exact_guidance() : o.step == "exact";
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
  auto permutation = torch::randperm(x0.size(0), gen, torch::kInt64);
  std::vector<std::string> feature_names;
  for (int64_t f = 0; f < spec.obs_dim; ++f)
    feature_names.push_back(static_cast<size_t>(f) < spec.obs_features.size()
                                ? spec.obs_features[static_cast<size_t>(f)]
                                : "f" + std::to_string(f));

  nlohmann::json report;
  report["purifier"] = algos::to_string(mo.purifier);
  report["features"] = feature_names;
  for (const auto& g : groups)
    report["groups"].push_back({{"name", g.name}, {"features", g.features}});
  for (int64_t from : froms)
    for (double scale : scales)
      for (double power : powers) {
        if (from < 1 || from > mo.diffusion.steps)
          throw UserError("inspect-filter: --purify-from must be in 1.." +
                          std::to_string(mo.diffusion.steps) + ", got " + std::to_string(from));
        algos::PurifySettings settings;
        settings.purify_from = from;
        settings.scale = scale;
        settings.exact = exact;
        settings.purity_power = power;
        nlohmann::json entry = {{"purify_from", from},
                                {"scale", scale},
                                {"purity_power", power},
                                {"step", exact ? "exact" : "first_order"}};
        auto g0 = gen.clone();
        auto base = algorithm.purifier().purify(x0, context, g0, settings);
        for (const auto& g : groups) {
          auto index = torch::tensor(g.features, torch::kInt64);
          auto resampled = x0.clone();
          resampled.index_copy_(2, index, x0.index_select(0, permutation).index_select(2, index));
          auto g1 = gen.clone();
          auto out = algorithm.purifier().purify(resampled, context, g1, settings);
          // Mean |change| per feature over rows and agents, one value per feature of the group.
          const auto per_feature = [&](const torch::Tensor& change) {
            auto mean = change.index_select(2, index).abs().mean(std::vector<int64_t>{0, 1});
            mean = mean.to(torch::kFloat64).contiguous();
            return std::vector<double>(mean.data_ptr<double>(),
                                       mean.data_ptr<double>() + mean.numel());
          };
          const std::vector<double> input_change = per_feature(resampled - x0);
          const std::vector<double> output_change = per_feature(out - base);
          double input_total = 0, output_total = 0;
          for (size_t i = 0; i < g.features.size(); ++i) {
            input_total += input_change[i];
            output_total += output_change[i];
            // The same ratio feature by feature (null for a feature the rows never vary):
            // which of a group's features the filter keeps, e.g. one of several task features
            // that say the same thing.
            entry["feature_sensitivity"][feature_names[static_cast<size_t>(g.features[i])]] =
                input_change[i] > 0 ? nlohmann::json(output_change[i] / input_change[i])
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
  return report;
}

}  // namespace utopia::runner
