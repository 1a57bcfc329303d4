// Helpers shared by the model-based learners' tests.
#pragma once

#include <cstdint>

#include "utopia/algos/model_based/model_based_options.h"

namespace utopia::test {

// A small learner acting from the first step: world model of width `width`, 4 x 4 latents.
inline algos::ModelBasedOptions small_model_based_options(int64_t width) {
  algos::ModelBasedOptions o;
  o.world_model.deter = o.world_model.hidden = o.world_model.embed = width;
  o.world_model.groups = o.world_model.classes = 4;
  o.diffusion.widths = {16};
  o.guidance.hidden = 16;
  o.behaviour.hidden = 16;
  o.prefill_steps = 0;
  return o;
}

}  // namespace utopia::test
