#include "utopia/runner/inspect_filter.h"

#include <ATen/CPUGeneratorImpl.h>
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
  const bool exact = o.step.empty() ? algorithm.purifier().exact_guidance() : o.step == "exact";
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
  auto permutation = torch::randperm(x0.size(0), gen, torch::kInt64);

  nlohmann::json report;
  report["purifier"] = algos::to_string(mo.purifier);
  for (const auto& g : groups)
    report["groups"].push_back({{"name", g.name}, {"features", g.features}});
  for (int64_t from : froms)
    for (double scale : scales) {
      if (from < 1 || from > mo.diffusion.steps)
        throw UserError("inspect-filter: --purify-from must be in 1.." +
                        std::to_string(mo.diffusion.steps) + ", got " + std::to_string(from));
      nlohmann::json entry = {
          {"purify_from", from}, {"scale", scale}, {"step", exact ? "exact" : "first_order"}};
      auto g0 = gen.clone();
      auto base = algorithm.purifier().purify(x0, context, g0, from, scale, exact);
      for (const auto& g : groups) {
        auto index = torch::tensor(g.features, torch::kInt64);
        auto resampled = x0.clone();
        resampled.index_copy_(2, index, x0.index_select(0, permutation).index_select(2, index));
        auto g1 = gen.clone();
        auto out = algorithm.purifier().purify(resampled, context, g1, from, scale, exact);
        const double input_change =
            (resampled - x0).index_select(2, index).abs().mean().item<double>();
        const double output_change =
            (out - base).index_select(2, index).abs().mean().item<double>();
        entry["sensitivity"][g.name] = input_change > 0 ? output_change / input_change : 0.0;
      }
      report["sweep"].push_back(entry);
    }
  auto split = algorithm.purifier().split_weights();
  if (split.defined())
    for (int64_t f = 0; f < spec.obs_dim; ++f) {
      const std::string feature = static_cast<size_t>(f) < spec.obs_features.size()
                                      ? spec.obs_features[static_cast<size_t>(f)]
                                      : "f" + std::to_string(f);
      report["split"][feature] = {split[0][f][0].item<double>(), split[0][f][1].item<double>(),
                                  split[0][f][2].item<double>()};
    }
  return report;
}

}  // namespace utopia::runner
