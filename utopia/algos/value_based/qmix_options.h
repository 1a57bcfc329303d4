// Options of the QMIX family (QMIX, VDN, IQL). Defaults are PyMARL's `qmix.yaml` +
// `default.yaml`; `experiments/mmdp_qmix_pymarl2.json` holds the PyMARL2 preset.
#pragma once

#include <cstdint>
#include <string>

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

struct QmixOptions {
  std::string mixer = "qmix";  // "qmix" | "vdn" (sum) | "none" (IQL); set by the algo name
  // Agent network.
  int64_t rnn_hidden = 64;
  bool obs_agent_id = true;     // one-hot agent id appended to the input
  bool obs_last_action = true;  // one-hot previous action appended to the input
  // Mixer.
  int64_t mixing_embed = 32;
  int64_t hypernet_hidden = 64;
  // Optimisation.
  std::string optimizer = "rmsprop";  // "rmsprop" | "adam"
  double lr = 5e-4;
  double optim_alpha = 0.99;  // RMSprop smoothing
  double optim_eps = 1e-5;
  double grad_clip = 10.0;        // L2 norm
  int64_t batch_size = 32;        // episodes per update
  int64_t updates_per_batch = 1;  // gradient steps per collected batch of episodes
  // Targets.
  double gamma = 0.99;
  double td_lambda = 0.0;  // 0: one-step targets; PyMARL2 uses 0.6
  bool double_q = true;
  int64_t target_update_interval = 200;  // episodes between hard copies (when target_tau = 0)
  double target_tau = 0.0;               // > 0: soft update after every gradient step
  // Replay and exploration.
  int64_t buffer_size = 5000;  // episodes
  double epsilon_start = 1.0;
  double epsilon_finish = 0.05;
  int64_t epsilon_anneal_steps = 50000;  // env steps
};

// Reads the `algo` section for algorithm `name` (qmix, vdn or iql).
QmixOptions parse_qmix_options(ConfigReader& config, const std::string& name);

// Linear annealing of epsilon over env steps.
double epsilon_at(const QmixOptions& options, int64_t env_steps);

}  // namespace utopia::algos
