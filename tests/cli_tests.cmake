# The `utopia` command end to end: exit codes, first lines of messages, run/eval/resume.
set(UTOPIA_BIN $<TARGET_FILE:utopia>)
set(CLI_WORK ${CMAKE_CURRENT_BINARY_DIR}/cli_work)
set(EXPERIMENTS ${PROJECT_SOURCE_DIR}/experiments)

function(utopia_cli_test name code regex)
  add_test(NAME cli.${name}
           COMMAND ${CMAKE_COMMAND} "-DCOMMAND=${ARGN}" -DEXPECT_CODE=${code}
                   "-DEXPECT_OUTPUT=${regex}" -DWORKDIR=${CLI_WORK} -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_expect.cmake)
endfunction()
# The same for a command whose --out directory `fresh_dir` must not exist yet.
function(utopia_cli_test_fresh name code regex fresh_dir)
  add_test(NAME cli.${name}
           COMMAND ${CMAKE_COMMAND} "-DCOMMAND=${ARGN}" -DEXPECT_CODE=${code}
                   "-DEXPECT_OUTPUT=${regex}" -DWORKDIR=${CLI_WORK} -DFRESH_DIR=${fresh_dir}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_expect.cmake)
endfunction()

utopia_cli_test(list 0 "mmdp.*tiger_trap.*distractors.*qmix.*quickstart.json" ${UTOPIA_BIN} list)
utopia_cli_test(no_subcommand 2 "" ${UTOPIA_BIN})
utopia_cli_test(missing_file 2 "error: cannot open experiment file" ${UTOPIA_BIN} run nowhere.json)
utopia_cli_test(bad_key 2 "error: unknown config key \"algo.lrr\" \\(did you mean \"algo.lr\"\\?\\)"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/mmdp_qmix.json --set algo.lrr=0.1)
utopia_cli_test(bad_value 2 "error: config key \"algo.gamma\" is out of range"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/mmdp_qmix.json --set algo.gamma=2)
utopia_cli_test(bad_override 2 "not of the form PATH=VALUE"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/mmdp_qmix.json --set algo.lr)
utopia_cli_test(resume_not_a_run 2 "is not a run directory" ${UTOPIA_BIN} resume ${CLI_WORK}/nothing)
utopia_cli_test(out_is_a_file 2 "is a file, not a directory"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/mmdp_qmix.json --out ${EXPERIMENTS}/mmdp_qmix.json)
utopia_cli_test(eval_zero_episodes 2 "--episodes"
                ${UTOPIA_BIN} eval ${CLI_WORK}/nothing --episodes 0)
utopia_cli_test(huge_integer 2 "\"train.seed\" is out of range: 18446744073709551615 is not <= 9223372036854775807"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/mmdp_qmix.json --set train.seed=18446744073709551615)
utopia_cli_test(name_outside_runs 2 "config key \"name\" is \"../../x\": a run name must be a relative path inside runs/"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/mmdp_qmix.json --set name=\"../../x\")
utopia_cli_test(envbench_zero_steps 2 "--steps: Value 0 not in range 1 to 1099511627776"
                ${UTOPIA_BIN} envbench --steps 0)

# run -> eval -> resume with a raised budget -> eval of a corrupted checkpoint.
add_test(NAME cli.run_eval_resume
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_run_eval_resume.sh ${UTOPIA_BIN}
                 ${EXPERIMENTS}/mmdp_qmix.json ${CLI_WORK}/run_eval_resume)
# utopia fork: the same numbers without changes, changes that take effect, refusals.
add_test(NAME cli.fork
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_fork.sh ${UTOPIA_BIN}
                 ${EXPERIMENTS}/mmdp_qmix.json ${CLI_WORK}/fork)
# SIGTERM saves a checkpoint (exit 130) and the run resumes to its budget.
add_test(NAME cli.sigterm_resume
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_sigterm_resume.sh ${UTOPIA_BIN}
                 ${EXPERIMENTS}/mmdp_qmix.json ${CLI_WORK}/sigterm)
# One writer per run, a failed write loses nothing, NaN from an env, eval and SIGTERM.
add_test(NAME cli.hardening
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_hardening.sh ${UTOPIA_BIN} ${EXPERIMENTS}
                 ${CLI_WORK}/hardening)
# Signals while an external env hangs; nothing an env starts outlives utopia.
add_test(NAME cli.signals
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_signals.sh ${UTOPIA_BIN} ${EXPERIMENTS}
                 ${CLI_WORK}/signals)
# utopia bench: stop and resume, a failing cell, changed and bad suite files.
add_test(NAME cli.bench
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_bench.sh ${UTOPIA_BIN} ${PROJECT_SOURCE_DIR}
                 ${CLI_WORK}/bench)
# Data parallel on 2 local ranks: shards, exact resume, SIGKILL of a rank, mismatched ranks.
add_test(NAME cli.distributed
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_distributed.sh ${UTOPIA_BIN} ${EXPERIMENTS}
                 ${CLI_WORK}/distributed)
# inspect-filter on a small UTOPIA run: group and feature tables, --json, refusals.
add_test(NAME cli.inspect_filter
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_inspect_filter.sh ${UTOPIA_BIN} ${EXPERIMENTS}
                 ${CLI_WORK}/inspect_filter)
set_tests_properties(cli.run_eval_resume cli.fork cli.sigterm_resume cli.hardening cli.signals cli.bench
                     cli.distributed cli.inspect_filter PROPERTIES TIMEOUT 300)
# utopia bench --launcher slurm on a one-node Slurm started for the test (root and
# Debian's slurmctld, slurmd, slurm-client and munge; skipped without them).
add_test(NAME cli.slurm
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_slurm.sh ${UTOPIA_BIN} ${PROJECT_SOURCE_DIR}
                 ${CLI_WORK}/slurm)
set_tests_properties(cli.slurm PROPERTIES TIMEOUT 400 SKIP_RETURN_CODE 77 LABELS slurm)

# smacsim against its built-in AI, 40 greedy episodes each: SMAC's focus-fire heuristic
# wins most battles on 3m and 8m and loses corridor; random loses.
foreach(case "3m;0\\.[5-9][0-9]|1\\.00" "8m;0\\.[5-9][0-9]|1\\.00" "corridor;0\\.[01][0-9]")
  list(GET case 0 map)
  list(GET case 1 rate)
  utopia_cli_test_fresh(smacsim_heuristic_${map} 0 "eval win rate +(${rate})\n"
                        ${CLI_WORK}/heuristic_${map}
                        ${UTOPIA_BIN} run ${EXPERIMENTS}/smacsim_heuristic.json --set env.map=${map}
                        --set eval.episodes=40 --out ${CLI_WORK}/heuristic_${map} --quiet)
endforeach()
utopia_cli_test_fresh(smacsim_random_3m 0 "eval win rate +0\\.0[0-4]\n" ${CLI_WORK}/random_3m
                      ${UTOPIA_BIN} run ${EXPERIMENTS}/smacsim_random.json --set eval.episodes=40
                      --out ${CLI_WORK}/random_3m --quiet)

# smacsim tools: env throughput as JSON, and an episode rendered to SVG.
utopia_cli_test(envbench_json 0 "\"agent_steps_per_s\":[0-9.e+]+.*\"env_steps_per_s\":[0-9.e+]+"
                ${UTOPIA_BIN} envbench --env smacsim --map 3m --steps 2000 --json)
utopia_cli_test(envbench_bad_map 2 "error: config key \"env.map\" has an unknown value \"3mm\" \\(did you mean \"3m\"\\?\\)"
                ${UTOPIA_BIN} envbench --map 3mm --steps 10)
utopia_cli_test(render_svg 0 "wrote .*render_3m.svg: [0-9]+ steps"
                ${UTOPIA_BIN} render --map 3m --policy heuristic --out ${CLI_WORK}/render_3m.svg)
utopia_cli_test(render_heuristic_obs 0 "wrote .*render_obs.svg: [0-9]+ steps"
                ${UTOPIA_BIN} render --map 8m --policy heuristic_obs --out ${CLI_WORK}/render_obs.svg)
utopia_cli_test(render_unknown_policy 2 "--policy \"nope\": expected heuristic, heuristic_obs, random or a run directory"
                ${UTOPIA_BIN} render --policy nope --out ${CLI_WORK}/x.svg)
utopia_cli_test(render_not_smacsim 2 "error: utopia render draws smacsim episodes only"
                ${UTOPIA_BIN} render --policy ${CLI_WORK}/run_eval_resume --out ${CLI_WORK}/x.svg)
set_tests_properties(cli.render_not_smacsim PROPERTIES DEPENDS cli.run_eval_resume)
add_test(NAME cli.render_run
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_render_run.sh ${UTOPIA_BIN}
                 ${EXPERIMENTS}/smacsim_3m_noisy_mappo.json ${CLI_WORK}/render_run)

# The external-env bridge: QMIX on the Python mmdp learns the optimum; a child that
# crashes mid-run stops the run with a clear error, its checkpoint intact, no child left.
utopia_cli_test(external_mmdp_qmix 0 "eval end step +5.00 \\(optimum 5\\)"
                ${UTOPIA_BIN} run ${EXPERIMENTS}/external/mmdp_qmix.json --quiet)
add_test(NAME cli.external_fault
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_external_fault.sh ${UTOPIA_BIN}
                 ${EXPERIMENTS}/external/mmdp_qmix.json
                 ${CMAKE_CURRENT_SOURCE_DIR}/external/faulty_server.py ${CLI_WORK}/external_fault)
set_tests_properties(cli.external_mmdp_qmix cli.external_fault PROPERTIES TIMEOUT 300)
