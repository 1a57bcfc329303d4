#!/usr/bin/env bash
# Checks that two builds give the same numbers: every case below is run by both binaries
# (one thread, same seed, small budgets) and must give identical metrics rows (timing
# columns aside) and a bit-identical parameter digest (`utopia digest`). Run it around a
# refactor that must not change results:
#   cp build/utopia /tmp/utopia-before    # before the change
#   ... change, rebuild ...
#   bash tests/same_numbers.sh /tmp/utopia-before build/utopia [WORK_DIR]
# When the change renames config keys, give the old binary its own experiment files:
#   git worktree add /tmp/before-tree COMMIT; OLD_TREE=/tmp/before-tree bash tests/same_numbers.sh ...
# ONLY="name1 name2" runs only those cases. Exit code 0 when every case matches, 1 otherwise (each mismatch is printed).
set -uo pipefail
if [ $# -lt 2 ]; then
  echo "usage: bash tests/same_numbers.sh OLD_UTOPIA NEW_UTOPIA [WORK_DIR]" >&2
  exit 2
fi
old="$(realpath "$1")"
new="$(realpath "$2")"
work="${3:-$(mktemp -d /tmp/same_numbers.XXXXXX)}"
cd "$(dirname "$0")/.."
mkdir -p "$work"

# name | experiment file | overrides (small budgets; every other value as shipped)
cases=(
  "mmdp_qmix|experiments/mmdp_qmix.json|train.env_steps=3000 eval.interval=1000"
  "mmdp_qmix_pymarl2|experiments/mmdp_qmix_pymarl2.json|train.env_steps=3000 eval.interval=1000"
  "mmdp_qmix_50_episodes|experiments/mmdp_qmix_50_episodes.json|train.episodes=20"
  "mmdp_vdn|experiments/mmdp_vdn.json|train.env_steps=3000 eval.interval=1000"
  "mmdp_iql|experiments/mmdp_iql.json|train.env_steps=3000 eval.interval=1000"
  "mmdp_mappo|experiments/mmdp_mappo.json|train.env_steps=3000 eval.interval=1000"
  "mmdp_mappo_r1|experiments/mmdp_mappo_r1.json|train.env_steps=3000 eval.interval=1000"
  "mmdp_utopia|experiments/mmdp_utopia.json|train.episodes=12 eval.interval=400"
  "mmdp_utopia_filter|experiments/mmdp_utopia_filter.json|train.episodes=12 eval.interval=400"
  "mmdp_dreamer_ma|experiments/mmdp_dreamer_ma.json|train.episodes=12 eval.interval=400"
  "mmdp_utopia_diffusion|experiments/mmdp_utopia.json|train.episodes=12 eval.interval=400 algo.purifier=diffusion"
  "mmdp_utopia_vae|experiments/mmdp_utopia.json|train.episodes=12 eval.interval=400 algo.purifier=vae_shared"
  "mmdp_utopia_identity|experiments/mmdp_utopia.json|train.episodes=12 eval.interval=400 algo.purifier=identity"
  "mmdp_utopia_ddim_exact|experiments/mmdp_utopia.json|train.episodes=12 eval.interval=400 algo.diffusion.sampler=ddim algo.guidance.step=exact algo.diffusion.schedule=linear"
  "mmdp_utopia_actor_critic|experiments/mmdp_utopia.json|train.episodes=12 eval.interval=400 algo.behaviour.algo=actor_critic algo.horizon.mode=fixed algo.world_model.reward_head=mse"
  "tiger_trap_qmix|experiments/tiger_trap_qmix.json|train.env_steps=2000 eval.interval=1000"
  "tiger_trap_mappo|experiments/tiger_trap_mappo.json|train.env_steps=2000 eval.interval=1000"
  "smacsim_3m_qmix|experiments/smacsim_3m_qmix.json|train.env_steps=3000 eval.interval=1000 eval.episodes=4"
  "smacsim_3m_mappo|experiments/smacsim_3m_mappo.json|train.env_steps=3000 eval.interval=1000 eval.episodes=4"
  "smacsim_3m_utopia|experiments/smacsim_3m_utopia.json|train.env_steps=3000 eval.interval=1500 eval.episodes=4 algo.prefill_steps=1000"
  "smacsim_3m_vae_encoder|experiments/ablations/smacsim_3m_vae_encoder.json|train.env_steps=2500 eval.interval=1500 eval.episodes=4 algo.prefill_steps=1000"
  "smacsim_3m_dreamer_ma|experiments/smacsim_3m_dreamer_ma.json|train.env_steps=2500 eval.interval=1500 eval.episodes=4 algo.prefill_steps=1000"
)

# metrics.jsonl without the columns that measure time.
strip_timing() {
  python3 tests/rows_without_timing.py "$1"
}

failed=0
for c in "${cases[@]}"; do
  IFS='|' read -r name file overrides <<<"$c"
  if [ -n "${ONLY:-}" ] && [[ " $ONLY " != *" $name "* ]]; then continue; fi
  args=(--set train.threads=1 --set log.interval=500 --set checkpoint.interval=1000000000)
  for o in $overrides; do args+=(--set "$o"); done
  for which in old new; do
    bin="$old"
    tree="${OLD_TREE:-.}"
    [ "$which" = new ] && bin="$new" && tree=.
    rm -rf "$work/$name.$which"
    if ! (cd "$tree" && "$bin" run "$file" "${args[@]}" --quiet --out "$work/$name.$which" >"$work/$name.$which.out" 2>&1); then
      echo "FAIL $name: the $which binary failed (see $work/$name.$which.out)"
      failed=1
      continue 2
    fi
    strip_timing "$work/$name.$which/metrics.jsonl" >"$work/$name.$which.rows"
    if ! "$bin" digest "$work/$name.$which" >"$work/$name.$which.digest.out" 2>&1; then
      echo "FAIL $name: digest by the $which binary failed: $(cat "$work/$name.$which.digest.out")"
      failed=1
      continue 2
    fi
    grep -v '^checkpoint' "$work/$name.$which.digest.out" >"$work/$name.$which.digest"
  done
  if ! cmp -s "$work/$name.old.rows" "$work/$name.new.rows"; then
    echo "FAIL $name: metrics rows differ"
    diff "$work/$name.old.rows" "$work/$name.new.rows" | head -5
    failed=1
  elif ! cmp -s "$work/$name.old.digest" "$work/$name.new.digest"; then
    echo "FAIL $name: parameters differ"
    diff "$work/$name.old.digest" "$work/$name.new.digest"
    failed=1
  else
    echo "same $name: $(wc -l <"$work/$name.new.rows") rows, $(tr '\n' ' ' <"$work/$name.new.digest")"
  fi
done
[ $failed = 0 ] && echo "all cases give the same numbers" || echo "some cases differ"
exit $failed
