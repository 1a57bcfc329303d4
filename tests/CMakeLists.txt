include(Catch)

add_library(utopia_catch_main OBJECT catch_main.cpp)
target_link_libraries(utopia_catch_main PUBLIC Catch2::Catch2)

# Tests of the LibTorch-free layers.
add_executable(test_core test_config.cpp test_checkpoint_file.cpp test_metrics.cpp test_rng.cpp
                         test_stop_signal.cpp)
target_link_libraries(test_core PRIVATE utopia_core utopia_catch_main)
utopia_warnings(test_core)
catch_discover_tests(test_core)

add_executable(test_envs test_env_conformance.cpp test_mmdp.cpp test_tiger_trap.cpp test_wrappers.cpp test_smacsim.cpp
                         test_external_env.cpp)
target_link_libraries(test_envs PRIVATE utopia_envs utopia_catch_main)
target_compile_definitions(test_envs PRIVATE UTOPIA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
utopia_warnings(test_envs)
catch_discover_tests(test_envs)

# Tests of modules, algorithms and the runner.
add_executable(test_lib test_qmix_modules.cpp test_td_lambda.cpp test_experiment_config.cpp
                        test_resume.cpp test_shipped_experiments.cpp test_mappo.cpp
                        test_diffusion.cpp test_world_model.cpp test_model_based_diagnostics.cpp
                        test_scripted.cpp test_distributed.cpp test_batch_noise.cpp
                        test_episode_buffer.cpp test_bench.cpp test_compute_info.cpp
                        test_real_episodes.cpp test_weight_average.cpp test_inspect_filter.cpp
                        test_evaluate_checkpoints.cpp test_fork.cpp)
target_link_libraries(test_lib PRIVATE utopia_lib utopia_catch_main)
target_compile_definitions(test_lib PRIVATE UTOPIA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
utopia_warnings(test_lib)
if(UTOPIA_USE_PCH)
  target_precompile_headers(test_lib REUSE_FROM utopia_modules)
endif()
catch_discover_tests(test_lib PROPERTIES TIMEOUT 600)

# The command line: exit codes and messages.
include(${CMAKE_CURRENT_SOURCE_DIR}/cli_tests.cmake)

# The Python side: the external-env bridge and the plotting script. Debian's python3 when
# present (numpy and matplotlib come from Debian packages); tests needing them skip
# elsewhere.
if(EXISTS /usr/bin/python3)
  set(UTOPIA_TEST_PYTHON /usr/bin/python3)
else()
  set(UTOPIA_TEST_PYTHON python3)
endif()
add_test(NAME python.utopia_env
         COMMAND ${UTOPIA_TEST_PYTHON} -m unittest discover -s ${CMAKE_CURRENT_SOURCE_DIR}/python -v)
