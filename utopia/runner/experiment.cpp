#include "utopia/runner/experiment.h"

#include <filesystem>

#include <fmt/format.h>

#include "envs/registry.h"
#include "utopia/algos/registry.h"
#include "utopia/core/config.h"
#include "utopia/core/errors.h"
#include "utopia/core/experiment_file.h"

namespace utopia::runner {

using nlohmann::json;

namespace {

// A run name becomes directories under runs/: relative, no "." or ".." parts, so a run
// can never be written outside runs/.
void check_run_name(const std::string& name) {
  bool ok = !name.empty() && name.front() != '/' && name.back() != '/';
  size_t start = 0;
  while (ok && start <= name.size()) {
    size_t end = name.find('/', start);
    if (end == std::string::npos) end = name.size();
    std::string part = name.substr(start, end - start);
    ok = !part.empty() && part != "." && part != "..";
    start = end + 1;
  }
  if (!ok)
    throw ConfigError(fmt::format(
        "config key \"name\" is \"{}\": a run name must be a relative path inside runs/ "
        "without empty, \".\" or \"..\" parts.",
        name.size() > 200 ? name.substr(0, 200) + "..." : name));
}

}  // namespace

Experiment parse_experiment(const json& input, const std::string& default_name) {
  Experiment e;
  json resolved = json::object();
  ConfigReader root(input, resolved, "");
  e.name = root.text("name", default_name);
  check_run_name(e.name);
  e.description = root.text("description", "");

  ConfigReader env = root.section("env");
  e.make_env = envs::parse_env_config(env);
  e.env_name = resolved["env"]["name"].get<std::string>();

  ConfigReader algo = root.section("algo");
  e.make_algorithm = algos::parse_algo_config(algo);
  e.algo_name = resolved["algo"]["name"].get<std::string>();

  ConfigReader train = root.section("train");
  e.train.env_steps = train.integer("env_steps", e.train.env_steps, 0);
  e.train.episodes = train.integer("episodes", e.train.episodes, 0);
  e.train.num_envs = static_cast<int>(train.integer("num_envs", e.train.num_envs, 1, 4096));
  e.train.seed =
      static_cast<uint64_t>(train.integer("seed", static_cast<int64_t>(e.train.seed), 0));
  e.train.threads = static_cast<int>(train.integer("threads", e.train.threads, 1, 256));

  ConfigReader eval = root.section("eval");
  e.eval.interval = eval.integer("interval", e.eval.interval, 1);
  e.eval.episodes = static_cast<int>(eval.integer("episodes", e.eval.episodes, 1, 100000));

  ConfigReader checkpoint = root.section("checkpoint");
  e.checkpoint.interval = checkpoint.integer("interval", e.checkpoint.interval, 1);
  e.checkpoint.keep = static_cast<int>(checkpoint.integer("keep", e.checkpoint.keep, 1, 1000));
  e.checkpoint.keep_steps = checkpoint.integer_list("keep_steps", e.checkpoint.keep_steps, 1);

  ConfigReader log = root.section("log");
  e.log.interval = log.integer("interval", e.log.interval, 0);
  e.log.progress = log.choice("progress", e.log.progress, {"auto", "plain", "off"});
  if (e.log.interval == 0) {
    e.log.interval = e.eval.interval;
  }

  check_unknown_keys(input, resolved);
  e.config = std::move(resolved);
  return e;
}

Experiment load_experiment(const std::string& path, const std::vector<std::string>& overrides,
                           std::optional<uint64_t> seed) {
  try {
    json config = load_experiment_file(path);
    for (const auto& o : overrides) apply_override(config, o);
    if (seed) config["train"]["seed"] = *seed;
    return parse_experiment(config, std::filesystem::path(path).stem().string());
  } catch (const ConfigError& error) {
    std::string what = error.what();
    if (what.find(path) != std::string::npos) throw;
    throw ConfigError(fmt::format("{} (experiment file \"{}\")", what, path));
  }
}

}  // namespace utopia::runner
