# Runs a command and checks its exit code and output:
#   cmake -DCOMMAND="a;b;c" -DEXPECT_CODE=2 -DEXPECT_OUTPUT=regex [-DWORKDIR=dir]
#         [-DFRESH_DIR=dir] -P cli_expect.cmake
# FRESH_DIR is removed first (a run's --out directory, so the test can run again).
if(FRESH_DIR)
  file(REMOVE_RECURSE "${FRESH_DIR}")
endif()
if(WORKDIR)
  file(MAKE_DIRECTORY "${WORKDIR}")
  set(dir_arg WORKING_DIRECTORY "${WORKDIR}")
endif()
execute_process(COMMAND ${COMMAND} ${dir_arg} RESULT_VARIABLE code OUTPUT_VARIABLE out ERROR_VARIABLE err)
message("exit code ${code}\nstdout:\n${out}\nstderr:\n${err}")
if(NOT "${code}" STREQUAL "${EXPECT_CODE}")
  message(FATAL_ERROR "expected exit code ${EXPECT_CODE}, got ${code}")
endif()
if(EXPECT_OUTPUT AND NOT "${out}${err}" MATCHES "${EXPECT_OUTPUT}")
  message(FATAL_ERROR "output does not match: ${EXPECT_OUTPUT}")
endif()
