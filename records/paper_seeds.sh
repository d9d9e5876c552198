#!/usr/bin/env bash
# Several seeds of one robot's paper preset on one GPU, one after another, each trained, evaluated
# and exported; resumable on the same machine (a run stopped by the time limit continues from its
# checkpoint, a finished one is skipped). PARALLEL=1 trains them side by side instead, as one
# process each: on one H100 three hexapod seeds side by side collected 3.9x and trained the
# predictor 3.4x slower each than one alone, 1.3x slower in all than one after another
# (benchmarks/RESULTS.md, "Seeds side by side").
#
#   records/paper_seeds.sh ROBOT OUT SEED...      (from the repository root)
#
# Each seed trains into runs/ROBOT-SEED (ARGS adds config flags to every seed, e.g.
# "--dynamics hybrid") and is exported to runs/ROBOT-SEED-export. OUT gets one archive a seed,
# ROBOT-SEED.tar.gz: its log, its run files without checkpoints and ROBOT-SEED-export/.
# LIMIT_S (default 560) stops the trainings in time to copy what they have (one after another:
# each gets the time left).
# Unpack each into a directory of its own and summarise the seeds with
# mjx-affordance seeds DIR-0 DIR-1 DIR-2 --out results/NAME/seeds.json
set -uo pipefail
robot=${1:?usage: paper_seeds.sh ROBOT OUT SEED...}
out=$(realpath -m "${2:?usage: paper_seeds.sh ROBOT OUT SEED...}")
shift 2
mkdir -p "$out" runs
py=${PYTHON:-python3}
limit=${LIMIT_S:-560}
"$py" -c "import jax, mujoco, sys; print(jax.__version__, mujoco.__version__, sys.version.split()[0], jax.devices())"

start=$SECONDS
one_seed() {  # SEED: train, then export, into runs/ROBOT-SEED, within the time left
    local run=runs/$robot-$1 resume= left=$((limit - (SECONDS - start)))
    [ -d "$run-export" ] && return  # trained, evaluated and exported before
    ((left > 30)) || { echo "skipped: $left s left"; return 1; }
    [ -f "$run/run.json" ] && resume=--resume
    # shellcheck disable=SC2086  # ARGS: one word per flag
    timeout "$left" "$py" -m mjx_affordance.cli train "$robot" --preset paper --seed "$1" \
        --out "$run" $resume ${ARGS:-} || return
    "$py" -m mjx_affordance.cli export "$run" --out "$run-export"
}

for seed in "$@"; do
    if [ "${PARALLEL:-0}" = 1 ]; then
        one_seed "$seed" >>"$out/$robot-$seed.log" 2>&1 &
    else
        one_seed "$seed" >>"$out/$robot-$seed.log" 2>&1
    fi
done
wait
echo "all seeds: $((SECONDS - start)) s"
for seed in "$@"; do  # one archive a seed: its log, run files and export
    run=runs/$robot-$seed
    tail -n 2 "$out/$robot-$seed.log"
    [ -d "$run" ] || continue
    files=$(find "$run" -maxdepth 1 -type f -printf '%f\n')
    # shellcheck disable=SC2086  # files: one word per file name (letters, digits, . _ -)
    tar czf "$out/$robot-$seed.tar.gz" -C "$out" "$robot-$seed.log" -C "$PWD/$run" $files \
        $([ -d "$run-export" ] && echo "-C $PWD/runs $robot-$seed-export") &&
        rm "$out/$robot-$seed.log"
done
exit 0
