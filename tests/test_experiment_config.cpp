// A table of bad experiment files and the message each must give; a good one resolves
// every default.
#include <filesystem>
#include <fstream>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "utopia/core/errors.h"
#include "utopia/runner/experiment.h"

using namespace utopia;
using nlohmann::json;

namespace {

json base_config() {
  return json::parse(R"({
    "env": {"name": "mmdp", "goal_reward": 20},
    "algo": {"name": "qmix", "lr": 0.0005},
    "train": {"env_steps": 1000}
  })");
}

json with(const std::string& patch_text) {
  json config = base_config();
  config.merge_patch(json::parse(patch_text));
  return config;
}

}  // namespace

TEST_CASE("bad experiment files are refused with a message naming the key", "[runner][config]") {
  struct Case {
    const char* what;
    json config;
    std::vector<std::string> message_parts;
  };
  std::vector<Case> cases = {
      {"misspelled section",
       with(R"({"trian": {"seed": 1}})"),
       {"unknown config key \"trian\"", "did you mean \"train\""}},
      {"misspelled algo key",
       with(R"({"algo": {"lrr": 0.1}})"),
       {"\"algo.lrr\"", "did you mean \"algo.lr\""}},
      {"misspelled nested wrapper key",
       with(R"({"env": {"wrappers": [{"name": "distractors", "kk": 2}]}})"),
       {"\"env.wrappers[0].kk\"", "did you mean \"env.wrappers[0].k\""}},
      {"key of another algorithm",
       with(R"({"algo": {"name": "vdn", "mixing_embed": 8}})"),
       {"\"algo.mixing_embed\""}},
      {"renamed PPO key of the behaviour phase",
       with(R"({"algo": {"name": "utopia", "behaviour": {"epochs": 2}}})"),
       {"\"algo.behaviour.epochs\"", "did you mean \"algo.behaviour.ppo_epochs\"", "renamed"}},
      {"renamed mini-batch key of the behaviour phase",
       with(R"({"algo": {"name": "dreamer_ma", "behaviour": {"minibatches": 2}}})"),
       {"\"algo.behaviour.minibatches\"", "did you mean \"algo.behaviour.num_mini_batch\""}},
      {"the old PPO key in MAPPO",
       with(R"({"algo": {"name": "mappo", "epochs": 2}})"),
       {"\"algo.epochs\"", "did you mean \"algo.ppo_epochs\""}},
      {"unknown algorithm",
       with(R"({"algo": {"name": "qmixx"}})"),
       {"\"algo.name\"", "\"qmixx\"", "did you mean \"qmix\""}},
      {"wrong type",
       with(R"({"algo": {"lr": "fast"}})"),
       {"\"algo.lr\"", "expected a number", "\"fast\""}},
      {"integer expected",
       with(R"({"train": {"num_envs": 1.5}})"),
       {"\"train.num_envs\"", "expected an integer"}},
      {"out of range",
       with(R"({"algo": {"gamma": 1.5}})"),
       {"\"algo.gamma\"", "1.5 is not in [0, 1]"}},
      {"below minimum",
       with(R"({"train": {"num_envs": 0}})"),
       {"\"train.num_envs\"", "0 is not in [1"}},
      {"missing required env name",
       with(R"({"env": {"name": null}})"),
       {"\"env.name\" is required but missing", "\"mmdp\"", "\"tiger_trap\""}},
      {"missing required algo name",
       with(R"({"algo": {"name": null}})"),
       {"\"algo.name\" is required but missing", "\"qmix\""}},
      {"misspelled env name",
       with(R"({"env": {"name": "mmpd"}})"),
       {"\"env.name\"", "unknown value \"mmpd\"", "did you mean \"mmdp\""}},
      {"misspelled wrapper name",
       with(R"({"env": {"wrappers": [{"name": "distractor"}]}})"),
       {"\"env.wrappers[0].name\"", "did you mean \"distractors\""}},
      {"value not in the allowed set",
       with(R"({"env": {"goal_reward": 7}})"),
       {"\"env.goal_reward\"", "7", "use one of 1, 20"}},
      {"bad choice",
       with(R"({"log": {"progress": "fancy"}})"),
       {"\"log.progress\"", "allowed are \"auto\", \"plain\", \"off\""}},
      {"section of the wrong type", with(R"({"env": "mmdp"})"), {"\"env\"", "expected an object"}},
      {"wrappers not a list",
       with(R"({"env": {"wrappers": {"name": "obs_noise"}}})"),
       {"\"env.wrappers\"", "an array of objects"}},
      {"negative KL target of the real update",
       with(R"({"algo": {"name": "utopia", "behaviour": {"real_target_kl": -0.01}}})"),
       {"\"algo.behaviour.real_target_kl\"", "-0.01 is not in [0"}},
      {"unknown advantage scale",
       with(R"({"algo": {"name": "dreamer_ma", "behaviour": {"advantage_scale": "std"}}})"),
       {"\"algo.behaviour.advantage_scale\"", "batch_std"}},
      {"advantage floor without the standardisation",
       with(
           R"({"algo": {"name": "utopia", "behaviour": {"advantage_scale": "return_range", "advantage_min_std": 1}}})"),
       {"algo.behaviour.advantage_min_std", "batch_std"}},
      {"imagination outlasting the world model",
       with(
           R"({"algo": {"name": "utopia", "behaviour_updates_until": 3000, "model_updates_until": 2000}})"),
       {"algo.behaviour_updates_until", "at most model_updates_until (2000)"}},
      {"fine-tuning settings without an end of imagination",
       with(
           R"({"algo": {"name": "utopia", "behaviour": {"real_episodes": 8}, "fine_tune": {"lr_scale": 0.5}}})"),
       {"algo.fine_tune", "behaviour_updates_until > 0", "(got 0 and 8)"}},
      {"flag of the wrong type",
       with(R"({"algo": {"double_q": 1}})"),
       {"\"algo.double_q\"", "true or false"}},
  };
  for (const auto& c : cases) {
    INFO(c.what << ": " << c.config.dump());
    bool threw = false;
    try {
      runner::parse_experiment(c.config, "test");
    } catch (const ConfigError& e) {
      threw = true;
      std::string message = e.what();
      INFO("message: " << message);
      for (const auto& part : c.message_parts) CHECK(message.find(part) != std::string::npos);
    }
    CHECK(threw);
  }
}

TEST_CASE("a good experiment resolves every default into its config", "[runner][config]") {
  auto x = runner::parse_experiment(base_config(), "test");
  REQUIRE(x.name == "test");
  REQUIRE(x.env_name == "mmdp");
  REQUIRE(x.algo_name == "qmix");
  REQUIRE(x.config["algo"]["batch_size"] == 32);
  REQUIRE(x.config["algo"]["optimizer"] == "rmsprop");
  REQUIRE(x.config["algo"]["epsilon_anneal_steps"] == 50000);
  REQUIRE(x.config["train"]["seed"] == 1);
  REQUIRE(x.config["env"]["wrappers"] == json::array());
  REQUIRE(x.log.interval == x.eval.interval);
  // The resolved config is itself a valid experiment and resolves to itself.
  auto again = runner::parse_experiment(x.config, "test");
  REQUIRE(again.config == x.config);
}

TEST_CASE("experiment files name themselves in errors", "[runner][config]") {
  REQUIRE_THROWS_WITH(runner::load_experiment("/nonexistent/x.json"),
                      Catch::Contains("cannot open experiment file \"/nonexistent/x.json\""));
  REQUIRE_THROWS_WITH(
      runner::load_experiment(UTOPIA_SOURCE_DIR "/experiments/mmdp_qmix.json", {"algo.lrr=0.1"}),
      Catch::Contains("did you mean \"algo.lr\"") && Catch::Contains("mmdp_qmix.json"));
}

TEST_CASE("a directory, deep nesting, a huge number or a huge value is a clear ConfigError",
          "[runner][config]") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "utopia_test_bad_files";
  fs::remove_all(dir);
  fs::create_directories(dir / "a_directory.json");
  REQUIRE_THROWS_AS(runner::load_experiment((dir / "a_directory.json").string()), ConfigError);
  REQUIRE_THROWS_WITH(runner::load_experiment((dir / "a_directory.json").string()),
                      Catch::Contains("is a directory"));
  auto write = [&](const char* name, const std::string& text) {
    std::ofstream((dir / name).string()) << text;
    return (dir / name).string();
  };
  // 70,000 levels inside a key: refused at level 65, no stack overflow.
  const std::string deep = write("deep.json", R"({"env": {"name": )" + std::string(70000, '[') +
                                                  std::string(70000, ']') + "}}");
  REQUIRE_THROWS_WITH(runner::load_experiment(deep),
                      Catch::Contains("deep.json") && Catch::Contains("more than 64 levels deep"));
  const std::string huge = write("huge.json", R"({"train": {"env_steps": 1e400}})");
  REQUIRE_THROWS_AS(runner::load_experiment(huge), ConfigError);
  REQUIRE_THROWS_WITH(runner::load_experiment(huge), Catch::Contains("huge.json"));
  // Wrong-type values are echoed cut: a 1000-element array by its size, a 60,000-character
  // string to 200 characters.
  std::string elements = "1";
  for (int i = 1; i < 1000; ++i) elements += ",1";
  const std::string wide =
      write("wide.json",
            R"({"env": {"name": "mmdp"}, "algo": {"name": "qmix", "lr": [)" + elements + "]}}");
  REQUIRE_THROWS_WITH(runner::load_experiment(wide),
                      Catch::Contains("\"algo.lr\"") && Catch::Contains("[... 1000 elements]"));
  const std::string long_text =
      write("long.json", R"({"env": {"name": "mmdp"}, "algo": {"name": "qmix", "lr": ")" +
                             std::string(60000, 'x') + "\"}}");
  try {
    runner::load_experiment(long_text);
    FAIL("no error");
  } catch (const ConfigError& e) {
    REQUIRE(std::string(e.what()).size() < 400);
    REQUIRE_THAT(e.what(), Catch::Contains("expected a number") && Catch::Contains("xxx..."));
  }
}
