#!/usr/bin/env bash
# Several seeds of one robot's paper preset, side by side on one GPU, each trained, evaluated and
# exported; resumable on the same machine (a run stopped by the time limit continues from its
# checkpoint).
#
#   records/paper_seeds.sh ROBOT OUT SEED...      (from the repository root)
#
# Each seed trains into runs/ROBOT-SEED (ARGS adds config flags to every seed, e.g.
# "--dynamics hybrid") and is exported to runs/ROBOT-SEED-export. OUT gets each seed's log, its
# run files without checkpoints (OUT/ROBOT-SEED) and its export (OUT/ROBOT-SEED-export).
# LIMIT_S (default 560) stops the trainings in time to copy what they have.
# Summarise the seeds with: mjx-affordance seeds OUT/ROBOT-* --out results/NAME/seeds.json
set -uo pipefail
robot=${1:?usage: paper_seeds.sh ROBOT OUT SEED...}
out=$(realpath -m "${2:?usage: paper_seeds.sh ROBOT OUT SEED...}")
shift 2
mkdir -p "$out" runs
py=${PYTHON:-python3}
limit=${LIMIT_S:-560}
"$py" -c "import jax, mujoco, sys; print(jax.__version__, mujoco.__version__, sys.version.split()[0], jax.devices())"

one_seed() {  # SEED: train, then export, into runs/ROBOT-SEED
    local run=runs/$robot-$1 resume=
    [ -f "$run/run.json" ] && resume=--resume
    # shellcheck disable=SC2086  # ARGS: one word per flag
    timeout "$limit" "$py" -m mjx_affordance.cli train "$robot" --preset paper --seed "$1" \
        --out "$run" $resume ${ARGS:-} || return
    [ -d "$run-export" ] || "$py" -m mjx_affordance.cli export "$run" --out "$run-export"
}

start=$SECONDS
for seed in "$@"; do
    one_seed "$seed" >"$out/$robot-$seed.log" 2>&1 &
done
wait
echo "all seeds: $((SECONDS - start)) s"
for seed in "$@"; do
    run=runs/$robot-$seed
    tail -n 2 "$out/$robot-$seed.log"
    mkdir -p "$out/$robot-$seed"
    find "$run" -maxdepth 1 -type f -exec cp {} "$out/$robot-$seed/" \;
    [ -d "$run-export" ] && cp -r "$run-export" "$out/"
done
exit 0
