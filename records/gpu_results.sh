#!/usr/bin/env bash
# The GPU records (results/hexapod-paper, results/rl-reacher, results/rl-hexapod), stage by
# stage, each resumable: a stage stopped by the time limit continues where it was on the next call
# (training from its last checkpoint, RL from its last complete (action space, seed) run).
#
#   records/gpu_results.sh OUT STAGE...     (from the repository root) stages, in this order:
#     hexapod        train hexapod --preset paper (HEXAPOD_RUN, default runs/hx), evaluate, export,
#                    walk_planners.py (the run's raw-sigma carry, then reset); HEXAPOD_ARGS adds
#                    config flags (e.g. "--seed 1")
#     reacher        train reacher --preset paper --no-evaluate (runs/reacher), export
#     rl-reacher     rl reacher --preset paper --seeds 3 on the reacher export (runs/rl-reacher)
#     rl-hexapod     rl hexapod --preset paper --seeds 3 on the hexapod export (runs/rl-hexapod)
#     rl-reacher-raw, rl-hexapod-raw   with RL_PARALLEL=1, the raw arm alone, in the background
#     rl-throughput  benchmarks/rl_throughput.py, both robots
#
# OUT gets each stage's log and a copy of its results (exports whole, runs without checkpoints).
# LIMIT_S (seconds from the start; default: none) skips a stage that would start with less than
# its minimum left and stops a running one in time to copy what it has. HEXAPOD_EXPORT and
# REACHER_EXPORT choose other trained proposers for the RL stages (default: the exports of the
# first two stages, HEXAPOD_RUN-export); PYTHON the interpreter (default python3).
# RL_REACHER_STEPS and RL_HEXAPOD_STEPS set num_timesteps (default 491 520 and 204 800: 2/3 and
# 1/2 of the presets', to fit 3 seeds x 2 action spaces into fewer device minutes;
# rl_throughput.py sizes them). PPO rounds num_timesteps up to whole training steps in each of
# its num_evals - 1 epochs: with the reacher preset's 24 576 env steps per training step and 11
# evaluations, to a multiple of 245 760 (368 640 runs 491 520).
# RL_PARALLEL=1 trains the RL stages' two action spaces side by side, as two processes on the one
# GPU (raw into runs/rl-ROBOT-raw), then joins the raw runs' history to runs/rl-ROBOT's and
# writes the metrics there with a resume that trains nothing.
# The stages rl-reacher-raw and rl-hexapod-raw start that raw process early, in the background
# (raw actions need no proposer): put one before the stage that trains the proposer, and its runs
# train beside it; the RL stage then waits for them (one raw process per directory, by flock).
set -uo pipefail
out=$(realpath -m "${1:?usage: gpu_results.sh OUT STAGE...}")
shift
mkdir -p "$out" runs
limit=${LIMIT_S:-1000000}
t0=$SECONDS
py=${PYTHON:-python3}
mj="$py -m mjx_affordance.cli"
hexapod_run=${HEXAPOD_RUN:-runs/hx}
hexapod_base=$(basename "$hexapod_run")
# OUT's copy of the run: hexapod-paper, or HEXAPOD_RUN's own name
hexapod_name=${HEXAPOD_RUN:+$hexapod_base}
hexapod_name=${hexapod_name:-hexapod-paper}
hexapod_set=${HEXAPOD_ARGS:-}
hexapod_export=${HEXAPOD_EXPORT:-$hexapod_run-export}
reacher_export=${REACHER_EXPORT:-runs/reacher-export}
reacher_steps=${RL_REACHER_STEPS:-491520}
hexapod_steps=${RL_HEXAPOD_STEPS:-204800}

stage() {  # NAME MIN_SECONDS COMMAND...: runs COMMAND into OUT/NAME.log within the time left
    local name=$1 need=$2 left=$((limit - (SECONDS - t0)))
    shift 2
    if ((left < need)); then
        echo "skip $name: $left s left, it needs $need"
        return 1
    fi
    echo "$name: $*"
    local start=$SECONDS rc=0
    timeout $((left - 10)) "$@" >"$out/$name.log" 2>&1 || rc=$?
    echo "$name: exit $rc after $((SECONDS - start)) s"
    tail -n 3 "$out/$name.log"
    return $rc
}

skipped() {  # REASON NAME...: says that the stages NAME... do not run
    local reason=$1 name
    shift
    for name in "$@"; do echo "skip $name: $reason"; done
}

resume_if_run() {  # DIR: "--resume" if DIR holds results to continue (its run.json marker)
    if [ -f "$1/run.json" ]; then echo --resume; fi
}

rl_cli() {  # ROBOT EXPORT STEPS OUT ARG...: rl ROBOT --preset paper --seeds 3 into OUT, with ARG...
    # shellcheck disable=SC2046  # resume_if_run: no word or one
    $mj rl "$1" --run "$2" --preset paper --seeds 3 $(resume_if_run "$4") \
        --num-timesteps "$3" "${@:5}" --out "$4"
}

rl_runs() {  # ROBOT EXPORT STEPS: rl into runs/rl-ROBOT
    local dir=runs/rl-$1
    if [ "${RL_PARALLEL:-0}" != 1 ]; then
        rl_cli "$@" "$dir"
        return
    fi
    raw_runs "$@" &
    local raw=$! rc=0
    rl_cli "$@" "$dir" --action-space affordance || rc=$?
    wait $raw || rc=$?
    ((rc == 0)) || return $rc
    "$py" - "$dir/history.json" "$dir-raw/history.json" <<'PY'
import json, pathlib, sys
joined, raw = (pathlib.Path(name) for name in sys.argv[1:])
history = json.loads(joined.read_text())
history["raw"] = json.loads(raw.read_text())["raw"]
joined.write_text(json.dumps(history, indent=1))
PY
    rl_cli "$@" "$dir"
}

raw_runs() {  # ROBOT EXPORT STEPS: rl_runs' raw arm, into runs/rl-ROBOT-raw (appends its log)
    {
        flock 9
        rl_cli "$@" "runs/rl-$1-raw" --action-space raw >>"$out/rl-$1-raw.log" 2>&1
    } 9>"runs/rl-$1-raw.lock"
}

export -f resume_if_run rl_cli rl_runs raw_runs  # run by stage's timeout, which stops them all
export py mj out

keep() {  # RUN_DIR NAME [all]: copies a run's files (with its checkpoints if "all") to OUT/NAME
    [ -d "$1" ] || return 0
    mkdir -p "$out/$2"
    if [ "${3:-}" = all ]; then
        cp -r "$1"/. "$out/$2/"
    else
        find "$1" -maxdepth 1 -type f -exec cp {} "$out/$2/" \;
    fi
}

"$py" -c "import jax, mujoco, sys; print(jax.__version__, mujoco.__version__, sys.version.split()[0], jax.devices())"
for name in "$@"; do
    case $name in
    hexapod)
        # Export and walks only from a finished run (train --resume returns at once if it is;
        # --resume only where the run exists: on a missing one it refuses).
        # A run already evaluated is not evaluated again: on a GPU the evaluation is not bitwise
        # repeatable, and a second one would overwrite the run's own metrics.json.
        evaluate=--evaluate
        [ -f "$hexapod_run/metrics.json" ] && evaluate=--no-evaluate
        # shellcheck disable=SC2086,SC2046  # hexapod_set: one word per override
        stage hexapod-train 200 $mj train hexapod --preset paper --out "$hexapod_run" \
            $(resume_if_run "$hexapod_run") $evaluate $hexapod_set
        trained=$?
        keep "$hexapod_run" "$hexapod_name"  # also where the walks are written
        if ((trained == 0)); then
            [ -d "$hexapod_run-export" ] ||
                stage hexapod-export 30 $mj export "$hexapod_run" --out "$hexapod_run-export"
            # Minimum seconds: the walks took 151 s on the H200 with a cold compilation cache and
            # 51-96 s on the H100 (results/hexapod-paper*), the reset walks 35-63 s.
            stage hexapod-walk 120 $py studies/walk_planners.py "$hexapod_run" \
                "$out/$hexapod_name/walk_planners.json" --modes continue restart measured_x2 \
                measured_then_learned_x2
            # The same learned planner with the predictor's raw sigma reset at every re-plan.
            stage hexapod-walk-reset 60 $py studies/walk_planners.py "$hexapod_run" \
                "$out/$hexapod_name/walk_planners_reset.json" --modes continue restart \
                --sigma reset
        else
            skipped "the training did not finish" hexapod-export hexapod-walk hexapod-walk-reset
        fi
        keep "$hexapod_run-export" "$hexapod_base-export" all
        ;;
    reacher)
        # shellcheck disable=SC2046
        if stage reacher-train 120 $mj train reacher --preset paper --out runs/reacher \
            --no-evaluate $(resume_if_run runs/reacher); then
            [ -d runs/reacher-export ] ||
                stage reacher-export 30 $mj export runs/reacher --out runs/reacher-export
        else
            skipped "the training did not finish" reacher-export
        fi
        keep runs/reacher-export reacher-export all
        ;;
    rl-reacher | rl-hexapod | rl-reacher-raw | rl-hexapod-raw)
        robot=${name#rl-}
        robot=${robot%-raw}
        export_dir=${robot}_export steps=${robot}_steps
        args=("$robot" "${!export_dir}" "${!steps}")
        if [ "$name" = "rl-$robot" ]; then
            stage "$name" 150 bash -c 'rl_runs "$@"' rl_runs "${args[@]}"
            keep "runs/$name" "$name"
        else  # the raw arm, in the background: the final wait and keep below
            stage "$name" 150 bash -c 'raw_runs "$@"' raw_runs "${args[@]}" &
        fi
        ;;
    rl-throughput)
        stage rl-throughput 120 $py benchmarks/rl_throughput.py --robots hexapod reacher \
            --out "$out/rl_throughput.json"
        ;;
    *)
        echo "unknown stage $name (hexapod, reacher, rl-reacher[-raw], rl-hexapod[-raw]," \
            "rl-throughput)"
        exit 2
        ;;
    esac
done
wait  # for a raw arm started in the background
for robot in reacher hexapod; do keep "runs/rl-$robot-raw" "rl-$robot-raw"; done
