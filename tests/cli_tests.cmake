# The `utopia` command end to end: exit codes, first lines of messages, run/eval/resume.
set(UTOPIA_BIN $<TARGET_FILE:utopia>)
set(CLI_WORK ${CMAKE_CURRENT_BINARY_DIR}/cli_work)
set(EXPERIMENTS ${PROJECT_SOURCE_DIR}/experiments)

function(utopia_cli_test name code regex)
  add_test(NAME cli.${name}
           COMMAND ${CMAKE_COMMAND} "-DCOMMAND=${ARGN}" -DEXPECT_CODE=${code}
                   "-DEXPECT_OUTPUT=${regex}" -DWORKDIR=${CLI_WORK} -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_expect.cmake)
endfunction()

utopia_cli_test(list 0 "mmdp.*tiger_trap.*distractors.*qmix.*quickstart.json" ${UTOPIA_BIN} list)
utopia_cli_test(no_subcommand 2 "" ${UTOPIA_BIN})
utopia_cli_test(missing_file 2 "error: cannot open experiment file" ${UTOPIA_BIN} run nowhere.json)
utopia_cli_test(bad_key 2 "error: unknown config key \"algo.lrr\" \\(did you mean \"algo.lr\"\\?\\)"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/quickstart.json --set algo.lrr=0.1)
utopia_cli_test(bad_value 2 "error: config key \"algo.gamma\" is out of range"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/quickstart.json --set algo.gamma=2)
utopia_cli_test(bad_override 2 "not of the form PATH=VALUE"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/quickstart.json --set algo.lr)
utopia_cli_test(resume_not_a_run 2 "is not a run directory" ${UTOPIA_BIN} resume ${CLI_WORK}/nothing)

# run -> eval -> resume with a raised budget -> eval of a corrupted checkpoint.
add_test(NAME cli.run_eval_resume
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_run_eval_resume.sh ${UTOPIA_BIN}
                 ${EXPERIMENTS}/quickstart.json ${CLI_WORK}/run_eval_resume)
# SIGTERM saves a checkpoint (exit 130) and the run resumes to its budget.
add_test(NAME cli.sigterm_resume
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_sigterm_resume.sh ${UTOPIA_BIN}
                 ${EXPERIMENTS}/mmdp_qmix.json ${CLI_WORK}/sigterm)
set_tests_properties(cli.run_eval_resume cli.sigterm_resume PROPERTIES TIMEOUT 300)
