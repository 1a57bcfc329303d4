cmake_minimum_required(VERSION 3.18)
project(utopia VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(UTOPIA_BUILD_TESTS "Build the Catch2 test suite" ON)
option(UTOPIA_USE_PCH "Precompile <torch/torch.h> for the LibTorch-heavy targets" ON)
# The simulators' instruction set: x86-64-v2 (SSE4.2, every x86-64 CPU since 2009) lets
# the compiler turn the per-loop selects into blends (smacsim 3m: +11% env steps/s, the
# same numbers to the last bit: no FMA). Set to "" for older CPUs.
set(UTOPIA_ENVS_ARCH "x86-64-v2" CACHE STRING "-march for the env simulators (empty: the compiler's default)")

include(cmake/Ccache.cmake)
include(cmake/Dependencies.cmake)
include(cmake/Warnings.cmake)

# Layers, bottom up: core (no LibTorch) <- envs (no LibTorch) <- distributed <- modules <- lib (data, algos, runner) <- cli.
add_library(utopia_core STATIC
  utopia/core/config.cpp
  utopia/core/experiment_file.cpp
  utopia/core/checkpoint_file.cpp
  utopia/core/metrics.cpp
  utopia/core/progress.cpp
  utopia/core/log.cpp
  utopia/core/file_io.cpp
  utopia/core/stop_signal.cpp)
target_include_directories(utopia_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(utopia_core PUBLIC nlohmann_json::nlohmann_json fmt::fmt PRIVATE ZLIB::ZLIB)
utopia_warnings(utopia_core)

add_library(utopia_envs STATIC
  envs/env.cpp
  envs/registry.cpp
  envs/vector_env.cpp
  envs/env_benchmark.cpp
  envs/mmdp/mmdp.cpp
  envs/tiger_trap/tiger_trap.cpp
  envs/smacsim/unit_stats.cpp
  envs/smacsim/maps.cpp
  envs/smacsim/smacsim.cpp
  envs/wrappers/wrapper.cpp
  envs/wrappers/distractors.cpp
  envs/wrappers/controlled_distractors.cpp
  envs/wrappers/obs_noise.cpp
  envs/external/child_process.cpp
  envs/external/protocol.cpp
  envs/external/external_env.cpp)
target_link_libraries(utopia_envs PUBLIC utopia_core Eigen3::Eigen)
# Lets experiment files start `python3 -m utopia_env ...` without installing the package.
target_compile_definitions(utopia_envs PRIVATE UTOPIA_PYTHON_DIR="${CMAKE_SOURCE_DIR}/python")
utopia_warnings(utopia_envs)
# The simulators never read errno: without it std::sqrt is one instruction, with no
# library-call branch (results are the same, IEEE sqrt either way). Aligned functions
# and loops keep their speed from depending on where unrelated code moves them: without
# it a change in the CLI alone moved smacsim 3m between 0.93 and 1.02 M env steps/s.
target_compile_options(utopia_envs PRIVATE -fno-math-errno -falign-functions=64 -falign-loops=32)
if(UTOPIA_ENVS_ARCH)
  # Only where both the compiler and this machine's CPU have it (we build where we run).
  include(CheckCXXSourceRuns)
  set(CMAKE_REQUIRED_FLAGS "-march=${UTOPIA_ENVS_ARCH}")
  check_cxx_source_runs("int main() { __builtin_cpu_init(); return __builtin_cpu_supports(\"sse4.2\") && __builtin_cpu_supports(\"popcnt\") ? 0 : 1; }"
                        UTOPIA_ENVS_ARCH_SUPPORTED)
  unset(CMAKE_REQUIRED_FLAGS)
  if(UTOPIA_ENVS_ARCH_SUPPORTED)
    target_compile_options(utopia_envs PRIVATE "-march=${UTOPIA_ENVS_ARCH}")
  endif()
endif()

# Data parallelism on LibTorch's c10d: TCPStore rendezvous, ProcessGroupGloo collectives.
add_library(utopia_distributed STATIC
  utopia/distributed/group.cpp
  utopia/distributed/gradient_average.cpp
  utopia/distributed/local_launch.cpp)
target_link_libraries(utopia_distributed PUBLIC utopia_core ${TORCH_LIBRARIES} PRIVATE ${UTOPIA_GLOO})
# c10d's Gloo classes are declared only with USE_C10D_GLOO (Debian's libtorch is built with it).
target_compile_definitions(utopia_distributed PRIVATE USE_C10D_GLOO)
utopia_warnings(utopia_distributed)

add_library(utopia_modules STATIC
  modules/recurrent_agent.cpp
  modules/qmix_mixer.cpp
  modules/policy_net.cpp
  modules/value_normalizer.cpp
  modules/mlp.cpp
  modules/agent_id.cpp
  modules/diffusion_schedule.cpp
  modules/unet_mlp_denoiser.cpp
  modules/guidance_model.cpp
  modules/rssm.cpp
  modules/two_hot.cpp
  modules/guided_sampling.cpp
  modules/agent_head.cpp
  modules/batch_noise.cpp)
target_link_libraries(utopia_modules PUBLIC utopia_core utopia_distributed ${TORCH_LIBRARIES})
utopia_warnings(utopia_modules)
if(UTOPIA_USE_PCH)
  target_precompile_headers(utopia_modules PRIVATE cmake/torch_pch.h)
endif()

add_library(utopia_lib STATIC
  utopia/data/episode_buffer.cpp
  utopia/algos/registry.cpp
  utopia/algos/serialize.cpp
  utopia/algos/weight_average.cpp
  utopia/algos/data_parallel.cpp
  utopia/algos/scripted/scripted.cpp
  utopia/algos/value_based/qmix_options.cpp
  utopia/algos/value_based/td_lambda.cpp
  utopia/algos/value_based/qmix.cpp
  utopia/algos/mappo/mappo_options.cpp
  utopia/algos/mappo/chunking.cpp
  utopia/algos/ppo/gae.cpp
  utopia/algos/ppo/ppo_loss.cpp
  utopia/algos/ppo/ppo_options.cpp
  utopia/algos/ppo/ppo_update.cpp
  utopia/algos/ppo/masks.cpp
  utopia/algos/ppo/return_scale.cpp
  utopia/algos/mappo/mappo.cpp
  utopia/algos/action_sampling.cpp
  utopia/algos/model_based/model_based_options.cpp
  utopia/algos/model_based/purifier.cpp
  utopia/algos/model_based/sequence_chunks.cpp
  utopia/algos/model_based/model_replay.cpp
  utopia/algos/model_based/real_episodes.cpp
  utopia/algos/model_based/world_model.cpp
  utopia/algos/model_based/imagination.cpp
  utopia/algos/model_based/model_based.cpp
  utopia/runner/experiment.cpp
  utopia/runner/episode_runner.cpp
  utopia/runner/checkpoint.cpp
  utopia/runner/trainer_state.cpp
  utopia/runner/trainer.cpp
  utopia/runner/load_run.cpp
  utopia/runner/fork.cpp
  utopia/runner/compute_info.cpp
  utopia/runner/inspect_filter.cpp
  utopia/runner/evaluate.cpp
  utopia/runner/evaluate_checkpoints.cpp
  utopia/runner/run_dir.cpp
  utopia/runner/render.cpp
  utopia/bench/suite.cpp
  utopia/bench/stats.cpp
  utopia/bench/report.cpp
  utopia/bench/bench_runner.cpp)
target_link_libraries(utopia_lib PUBLIC utopia_envs utopia_modules PRIVATE ${CMAKE_DL_LIBS})
# Where `utopia report` and `utopia plot` find python/utopia_plot.py.
target_compile_definitions(utopia_lib PRIVATE UTOPIA_PYTHON_DIR="${CMAKE_SOURCE_DIR}/python")
utopia_warnings(utopia_lib)
if(UTOPIA_USE_PCH)
  target_precompile_headers(utopia_lib REUSE_FROM utopia_modules)
endif()

add_executable(utopia utopia/cli/main.cpp)
target_link_libraries(utopia PRIVATE utopia_lib CLI11::CLI11)
target_compile_definitions(utopia PRIVATE UTOPIA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
utopia_warnings(utopia)

# The GEMM rate at the learners' shapes (a benchmark that prints figures; docs/results.md).
add_executable(utopia_gemm_rate tools/gemm_rate.cpp)
target_link_libraries(utopia_gemm_rate PRIVATE utopia_lib)
utopia_warnings(utopia_gemm_rate)

if(UTOPIA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
