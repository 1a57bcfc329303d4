#include "utopia/algos/action_sampling.h"

#include <algorithm>
#include <cmath>

namespace utopia::algos {

void choose_masked_actions(const float* z, const uint8_t* avail, int64_t rows, int64_t n_actions,
                           bool sample, std::mt19937_64& rng, std::vector<double>& p,
                           std::vector<int64_t>& actions) {
  actions.resize(static_cast<size_t>(rows));
  p.resize(static_cast<size_t>(n_actions));
  for (int64_t r = 0; r < rows; ++r) {
    const uint8_t* legal = avail + r * n_actions;
    const float* zr = z + r * n_actions;
    int64_t choice = -1;
    if (!sample) {
      for (int64_t a = 0; a < n_actions; ++a)
        if (legal[a] && (choice < 0 || zr[a] > zr[choice])) choice = a;
    } else {  // sample from the masked softmax
      double top = -1e300, total = 0;
      for (int64_t a = 0; a < n_actions; ++a)
        if (legal[a]) top = std::max(top, static_cast<double>(zr[a]));
      for (int64_t a = 0; a < n_actions; ++a)
        total += p[static_cast<size_t>(a)] = legal[a] ? std::exp(zr[a] - top) : 0.0;
      double u = std::uniform_real_distribution<double>(0.0, total)(rng);
      for (int64_t a = 0; a < n_actions && choice < 0; ++a) {
        if (!legal[a]) continue;
        u -= p[static_cast<size_t>(a)];
        if (u <= 0) choice = a;
      }
      if (choice < 0)  // rounding: the last legal action
        for (int64_t a = n_actions - 1; a >= 0 && choice < 0; --a)
          if (legal[a]) choice = a;
    }
    actions[static_cast<size_t>(r)] = choice < 0 ? 0 : choice;
  }
}

}  // namespace utopia::algos
