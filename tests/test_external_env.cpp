// The external env bridge: the wire format, exact agreement of the Python mmdp with
// the in-process one, every fault a child can commit, and that no child outlives its env.
#include <signal.h>

#include <cerrno>
#include <chrono>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "env_test_util.h"
#include "envs/external/external_env.h"
#include "envs/external/protocol.h"
#include "envs/mmdp/mmdp.h"
#include "envs/vector_env.h"
#include "utopia/core/errors.h"
#include "utopia/core/stop_signal.h"

using namespace utopia;
namespace protocol = utopia::envs::external_protocol;

namespace {

const std::string kSource = UTOPIA_SOURCE_DIR;

std::string mmdp_server_env(const std::string& extra = "") {
  return R"({"name": "external", "command": ["python3", "-m", "utopia_env", "mmdp"])" + extra + "}";
}

envs::ExternalEnvOptions faulty(const std::string& args, double timeout = 20.0) {
  envs::ExternalEnvOptions o;
  o.command = {"python3", kSource + "/tests/external/faulty_server.py"};
  std::string word;
  for (char c : args + " ") {
    if (c == ' ') {
      if (!word.empty()) o.command.push_back(word);
      word.clear();
    } else {
      word += c;
    }
  }
  o.timeout_seconds = timeout;
  o.startup_timeout_seconds = 20.0;
  return o;
}

bool process_gone(pid_t pid) { return ::kill(pid, 0) != 0 && errno == ESRCH; }

// A process that is not our child: gone, or a zombie waiting for whoever reaps orphans,
// within `seconds` (SIGKILL takes effect asynchronously).
bool ended_within(pid_t pid, double seconds) {
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000));
  for (;;) {
    std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
    std::string pid_field, command, state;
    if (!(stat >> pid_field >> command >> state) || state == "Z") return true;
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

// The Python mmdp server, with a `sleep` of its own standing in for a simulator process
// (StarCraft II); its PID is written to `pid_file`.
envs::ExternalEnvOptions server_with_grandchild(const std::string& pid_file) {
  envs::ExternalEnvOptions o;
  o.command = {"python3", "-m", "utopia_env", "mmdp", "--spawn-grandchild", pid_file};
  o.python_path = kSource + "/python";
  return o;
}

pid_t read_pid(const std::string& pid_file) {
  pid_t pid = 0;
  std::ifstream(pid_file) >> pid;
  return pid;
}

// Runs a fresh env of `options` through a reset and `steps` steps of action 1 (forward).
void drive(const envs::ExternalEnvOptions& options, int steps) {
  envs::ExternalEnv env(options);
  env.reset(1);
  const int64_t actions[2] = {1, 0};
  for (int i = 0; i < steps; ++i) env.step(actions);
}

std::string error_of(const envs::ExternalEnvOptions& options, int steps) {
  try {
    drive(options, steps);
  } catch (const envs::ExternalEnvError& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

TEST_CASE("base64 of the wire format encodes and decodes the RFC 4648 vectors", "[external]") {
  const std::vector<std::pair<std::string, std::string>> vectors = {{"", ""},
                                                                    {"f", "Zg=="},
                                                                    {"fo", "Zm8="},
                                                                    {"foo", "Zm9v"},
                                                                    {"foob", "Zm9vYg=="},
                                                                    {"fooba", "Zm9vYmE="},
                                                                    {"foobar", "Zm9vYmFy"}};
  for (const auto& [plain, coded] : vectors) {
    auto bytes = reinterpret_cast<const uint8_t*>(plain.data());
    REQUIRE(protocol::base64_encode(bytes, plain.size()) == coded);
    auto back = protocol::base64_decode(coded);
    REQUIRE(std::string(back.begin(), back.end()) == plain);
  }
  REQUIRE_THROWS_AS(protocol::base64_decode("Zm9"), protocol::ProtocolError);
  REQUIRE_THROWS_AS(protocol::base64_decode("Zm!v"), protocol::ProtocolError);
}

TEST_CASE("arrays arrive as lists or base64 little-endian float32, sizes checked", "[external]") {
  // 1.0f = 00 00 80 3f, -2.5f = 00 00 20 c0 (little-endian).
  const uint8_t raw[8] = {0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x20, 0xc0};
  nlohmann::json m = {{"b64", protocol::base64_encode(raw, 8)},
                      {"list", {1.0, -2.5}},
                      {"flags", {1, 0, true}},
                      {"flag_bytes", protocol::base64_encode(raw, 3)}};
  float out[2] = {0, 0};
  protocol::read_floats(m, "b64", 2, out);
  REQUIRE(out[0] == 1.0f);
  REQUIRE(out[1] == -2.5f);
  protocol::read_floats(m, "list", 2, out);
  REQUIRE(out[1] == -2.5f);
  uint8_t flags[3];
  protocol::read_flags(m, "flags", 3, flags);
  REQUIRE((flags[0] == 1 && flags[1] == 0 && flags[2] == 1));
  protocol::read_flags(m, "flag_bytes", 3, flags);
  REQUIRE((flags[0] == 0 && flags[1] == 0 && flags[2] == 1));
  REQUIRE_THROWS_WITH(protocol::read_floats(m, "b64", 3, out),
                      Catch::Contains("holds 2 values where the spec makes 3"));
  REQUIRE_THROWS_WITH(protocol::read_floats(m, "missing", 2, out),
                      Catch::Contains("no \"missing\""));
}

TEST_CASE("the Python mmdp through the bridge gives exactly the in-process episodes",
          "[external]") {
  // Three copies with auto-reset, distractors on top (wrappers run on this side), the
  // same random actions for both: every buffer equal at every step.
  const std::string wrappers = R"(, "wrappers": [{"name": "distractors", "k": 2}])";
  envs::VectorEnvOptions vo{3, 11, true};
  envs::VectorEnv bridged(test::env_maker(mmdp_server_env(wrappers)), vo);
  envs::VectorEnv local(
      test::env_maker(R"({"name": "mmdp", "wrappers": [{"name": "distractors", "k": 2}]})"), vo);
  REQUIRE(bridged.spec().obs_features == local.spec().obs_features);
  REQUIRE(bridged.spec().state_features == local.spec().state_features);
  REQUIRE(bridged.spec().noise_obs_features == local.spec().noise_obs_features);
  REQUIRE(bridged.spec().optimal_end_step == 5);
  REQUIRE(bridged.spec().reports_end_step);
  bridged.reset_all();
  local.reset_all();
  std::mt19937 rng(5);
  std::discrete_distribution<int64_t> action({1, 3, 1});  // stay, forward (mostly), back
  std::vector<int64_t> actions(6);
  int episodes = 0;
  for (int t = 0; t < 600; ++t) {
    for (auto& a : actions) a = action(rng);
    bridged.step(actions);
    local.step(actions);
    REQUIRE(bridged.obs() == local.obs());
    REQUIRE(bridged.state() == local.state());
    REQUIRE(bridged.avail_actions() == local.avail_actions());
    REQUIRE(bridged.rewards() == local.rewards());
    REQUIRE(bridged.terminated() == local.terminated());
    REQUIRE(bridged.truncated() == local.truncated());
    auto a = bridged.take_finished(), b = local.take_finished();
    REQUIRE(a.size() == b.size());
    for (size_t i = 0; i < a.size(); ++i) {
      REQUIRE(a[i].won == b[i].won);
      REQUIRE(a[i].length == b[i].length);
    }
    episodes += static_cast<int>(a.size());
  }
  REQUIRE(episodes > 30);
}

TEST_CASE("an impossible action is refused before it reaches the child", "[external]") {
  envs::ExternalEnv env(faulty("--fault crash --at step --after 99"));
  env.reset(0);
  const int64_t bad[2] = {0, 3};
  REQUIRE_THROWS_AS(env.step(bad), InvalidActionError);
  REQUIRE_THROWS_WITH(env.step(bad), Catch::Contains("agent 1") && Catch::Contains("{0, 1, 2}"));
}

TEST_CASE("every fault of a child gives an error naming it, its request and its stderr",
          "[external]") {
  const std::string server = "faulty_server.py";
  SECTION("a crash") {
    std::string e = error_of(faulty("--fault crash --at step --after 2"), 5);
    INFO(e);
    REQUIRE_THAT(e, Catch::Contains(server) && Catch::Contains("step 3 of an episode") &&
                        Catch::Contains("closed its output") &&
                        Catch::Contains("exited with status 3") &&
                        Catch::Contains("crashing on purpose"));
  }
  SECTION("a hang past the timeout") {
    std::string e = error_of(faulty("--fault hang --at reset", 0.5), 1);
    INFO(e);
    REQUIRE_THAT(e, Catch::Contains("reset (seed 1)") && Catch::Contains("no reply within 0.5 s") &&
                        Catch::Contains("killed by signal 9") &&
                        Catch::Contains("hanging on purpose"));
  }
  SECTION("a malformed line") {
    std::string e = error_of(faulty("--fault malformed --at step"), 1);
    INFO(e);
    REQUIRE_THAT(e, Catch::Contains("not one JSON object: \"this is not json\""));
  }
  SECTION("another protocol version") {
    std::string e = error_of(faulty("--fault version --at hello"), 0);
    INFO(e);
    REQUIRE_THAT(e, Catch::Contains("answering hello") &&
                        Catch::Contains("speaks protocol version 99, this framework speaks 1"));
  }
  SECTION("arrays of the wrong size") {
    std::string e = error_of(faulty("--fault wrong_size --at step --after 1"), 3);
    INFO(e);
    REQUIRE_THAT(e, Catch::Contains("step 2 of an episode") &&
                        Catch::Contains("\"obs\" holds 21 values where the spec makes 22"));
  }
  SECTION("an error reply") {
    std::string e = error_of(faulty("--fault error --at reset"), 0);
    INFO(e);
    REQUIRE_THAT(e, Catch::Contains("replied with an error: the env broke on purpose"));
  }
  SECTION("a command that does not exist") {
    envs::ExternalEnvOptions o;
    o.command = {"/nonexistent/utopia-env-server"};
    std::string e;
    try {
      envs::ExternalEnv env(o);
    } catch (const envs::ExternalEnvError& error) {
      e = error.what();
    }
    INFO(e);
    REQUIRE_THAT(e, Catch::Contains("exited with status 127") &&
                        Catch::Contains("cannot execute /nonexistent/utopia-env-server"));
  }
}

TEST_CASE("no child outlives its env, even one that ignores close and signals", "[external]") {
  pid_t polite = 0, stubborn = 0, crashed = 0;
  {
    envs::ExternalEnv env(faulty("--fault crash --at step --after 99"));
    env.reset(0);
    polite = env.child_pid();
    REQUIRE_FALSE(process_gone(polite));
  }
  REQUIRE(process_gone(polite));
  {
    envs::ExternalEnv env(faulty("--fault ignore_close --at close"));
    env.reset(0);
    stubborn = env.child_pid();
  }
  REQUIRE(process_gone(stubborn));  // killed after the grace period, and reaped
  try {
    envs::ExternalEnv env(faulty("--fault crash --at step"));
    crashed = env.child_pid();
    env.reset(0);
    const int64_t actions[2] = {0, 0};
    env.step(actions);
  } catch (const envs::ExternalEnvError&) {
  }
  REQUIRE(crashed > 0);
  REQUIRE(process_gone(crashed));
}

TEST_CASE("what a child starts ends with it: on close, on its crash, after a kill", "[external]") {
  const std::string pid_file = "grandchild_pid.txt";
  SECTION("a polite close") {
    {
      envs::ExternalEnv env(server_with_grandchild(pid_file));
      env.reset(0);
      REQUIRE_FALSE(ended_within(read_pid(pid_file), 0.0));
    }
    REQUIRE(ended_within(read_pid(pid_file), 5.0));
  }
  SECTION("the child killed under it") {
    pid_t grandchild = 0;
    try {
      envs::ExternalEnv env(server_with_grandchild(pid_file));
      env.reset(0);
      grandchild = read_pid(pid_file);
      ::kill(env.child_pid(), SIGKILL);
      const int64_t actions[2] = {0, 0};
      env.step(actions);
    } catch (const envs::ExternalEnvError& e) {
      REQUIRE_THAT(e.what(), Catch::Contains("killed by signal 9"));
    }
    REQUIRE(grandchild > 0);
    REQUIRE(ended_within(grandchild, 5.0));
  }
}

TEST_CASE("a stop signal ends the wait on a hung child within seconds, and the child",
          "[external]") {
  envs::ExternalEnv env(faulty("--fault hang --at reset", 600.0));
  const pid_t child = env.child_pid();
  request_stop_for_test();
  const auto start = std::chrono::steady_clock::now();
  std::string message;
  try {
    env.reset(1);
  } catch (const Interrupted& e) {
    message = e.what();
  }
  const double waited =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  clear_stop_for_test();
  INFO(message);
  REQUIRE_THAT(message, Catch::Contains("stop signal arrived while waiting") &&
                            Catch::Contains("reset (seed 1)") &&
                            Catch::Contains("killed by signal 9"));
  REQUIRE(waited < 10.0);  // the grace is 3 s; the child's own timeout was 600 s
  REQUIRE(process_gone(child));
}

TEST_CASE("after a stop signal a child that answers is still served", "[external]") {
  // The trainer finishes its batch after a signal; a responsive env must not be cut off
  // even once the grace has passed since the signal.
  envs::ExternalEnv env(faulty("--fault crash --at step --after 99"));
  request_stop_for_test();
  std::this_thread::sleep_for(std::chrono::milliseconds(3300));
  bool served = true;
  try {
    env.reset(1);
    const int64_t actions[2] = {1, 0};
    for (int i = 0; i < 5; ++i) env.step(actions);
  } catch (const Interrupted&) {
    served = false;
  }
  clear_stop_for_test();
  REQUIRE(served);
}

TEST_CASE("a handshake timeout names the setting that applied", "[external]") {
  envs::ExternalEnvOptions o = faulty("--fault hang --at hello");
  o.startup_timeout_seconds = 0.5;
  std::string e;
  try {
    envs::ExternalEnv env(o);
  } catch (const envs::ExternalEnvError& error) {
    e = error.what();
  }
  REQUIRE_THAT(e, Catch::Contains("no reply within 0.5 s (env.startup_timeout_seconds)"));
}

TEST_CASE("an external env section without a command names the key", "[external]") {
  REQUIRE_THROWS_AS(test::make(R"({"name": "external"})"), ConfigError);
  REQUIRE_THROWS_WITH(test::make(R"({"name": "external"})"),
                      Catch::Contains("env.command") && Catch::Contains("python3"));
  REQUIRE_THROWS_WITH(test::make(R"({"name": "external", "command": "python3 x"})"),
                      Catch::Contains("an array of strings"));
}
