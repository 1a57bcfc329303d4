// ConfigReader, unknown-key detection, extends and --set overrides.
#include <filesystem>
#include <fstream>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "utopia/core/config.h"
#include "utopia/core/errors.h"
#include "utopia/core/experiment_file.h"

using namespace utopia;
using nlohmann::json;
namespace fs = std::filesystem;

TEST_CASE("config reader returns defaults, given values, and records both", "[core][config]") {
  json input = {{"lr", 0.01}, {"batch", 16}, {"name", "qmix"}};
  json resolved;
  ConfigReader r(input, resolved, "algo");
  REQUIRE(r.real("lr", 5e-4, 0.0, 1.0) == 0.01);
  REQUIRE(r.integer("batch", 32, 1) == 16);
  REQUIRE(r.integer("buffer", 5000, 1) == 5000);
  REQUIRE(r.choice("name", "qmix", {"qmix", "vdn"}) == "qmix");
  REQUIRE(r.flag("double_q", true));
  REQUIRE(
      resolved ==
      json{{"lr", 0.01}, {"batch", 16}, {"buffer", 5000}, {"name", "qmix"}, {"double_q", true}});
  // An integral float is accepted as an integer (1e3 in JSON).
  json f = {{"n", 1e3}};
  json fr;
  REQUIRE(ConfigReader(f, fr, "").integer("n", 0) == 1000);
}

TEST_CASE("edit distance and suggestions", "[core][config]") {
  REQUIRE(edit_distance("kitten", "sitting") == 3);
  REQUIRE(edit_distance("", "abc") == 3);
  REQUIRE(edit_distance("lr", "lr") == 0);
  REQUIRE(closest_match("lerning_rate", {"learning_rate", "batch_size"}) == "learning_rate");
  REQUIRE(closest_match("zzzzzz", {"learning_rate", "batch_size"}).empty());
}

TEST_CASE("unknown keys are named with their path and the closest valid key", "[core][config]") {
  json input = {{"algo", {{"lrr", 0.1}}}};
  json resolved;
  ConfigReader root(input, resolved, "");
  auto algo = root.section("algo");
  algo.real("lr", 5e-4);
  REQUIRE_THROWS_WITH(
      check_unknown_keys(input, resolved),
      Catch::Contains("\"algo.lrr\"") && Catch::Contains("did you mean \"algo.lr\""));
}

namespace {
fs::path write_file(const fs::path& dir, const std::string& name, const std::string& text) {
  fs::create_directories(dir);
  std::ofstream(dir / name) << text;
  return dir / name;
}
}  // namespace

TEST_CASE("extends merges parent and child, overrides apply last", "[core][config]") {
  fs::path dir = fs::temp_directory_path() / "utopia_test_extends";
  fs::remove_all(dir);
  write_file(dir / "base", "parent.json",
             R"({"env": {"name": "mmdp", "goal_reward": 20}, "algo": {"lr": 0.1, "batch": 4},
                 "list": [1, 2]})");
  fs::path child = write_file(
      dir, "child.json", R"({"extends": "base/parent.json", "algo": {"lr": 0.2}, "list": [3]})");
  json merged = load_experiment_file(child.string());
  REQUIRE(merged["algo"]["lr"] == 0.2);
  REQUIRE(merged["algo"]["batch"] == 4);
  REQUIRE(merged["env"]["goal_reward"] == 20);
  REQUIRE(merged["list"] == json::array({3}));  // arrays are replaced whole
  REQUIRE_FALSE(merged.contains("extends"));

  apply_override(merged, "algo.lr=3e-4");
  apply_override(merged, "env.name=tiger_trap");  // not JSON: a plain string
  apply_override(merged, "train.seed=7");         // creates the section
  apply_override(merged, "list.0=9");
  REQUIRE(merged["algo"]["lr"] == 3e-4);
  REQUIRE(merged["env"]["name"] == "tiger_trap");
  REQUIRE(merged["train"]["seed"] == 7);
  REQUIRE(merged["list"][0] == 9);
  REQUIRE_THROWS_AS(apply_override(merged, "noequals"), ConfigError);
  REQUIRE_THROWS_WITH(apply_override(merged, "list.5=1"), Catch::Contains("past the end"));

  fs::path cycle = write_file(dir, "cycle.json", R"({"extends": "cycle.json"})");
  REQUIRE_THROWS_WITH(load_experiment_file(cycle.string()), Catch::Contains("cycle"));
  fs::path missing = write_file(dir, "missing.json", R"({"extends": "nowhere.json"})");
  REQUIRE_THROWS_WITH(load_experiment_file(missing.string()), Catch::Contains("does not exist"));
  fs::path broken = write_file(dir, "broken.json", R"({"env": )");
  REQUIRE_THROWS_WITH(load_experiment_file(broken.string()), Catch::Contains("not valid JSON"));
  fs::remove_all(dir);
}
