#!/usr/bin/env bash
# Every long run still to go, in two lanes of one learning run each (this machine's two cores), in the order the
# issues need them. Each step is resumable (benchmarks/runner.py: checkpoints outside the repository, finished runs
# skipped, rows never duplicated), so after a stop the same command continues where the lanes were:
#
#     bash benchmarks/backlog.sh            # both lanes in the background, logs in $SB3_FRPO_CACHE (lane1.log, lane2.log)
#     bash benchmarks/backlog.sh lane1      # one lane in the foreground
#     bash benchmarks/backlog.sh rows "Rows" # commit the rows so far with their summaries (tests/test_summaries.py)
#
# The lanes share the runs both list (the runner's claim: a run another process is running is waited for, not run
# twice, and a command's other runs go on meanwhile). The finished steps (the suite's float32 seeds, #45's runs) and
# the per-state runs on SB3's defaults (about 6.5 hours each, longer than a session) are in git history.
# A lane stops at the first step that fails (its log says which); the other goes on.
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE="${SB3_FRPO_CACHE:-$HOME/.cache/sb3-frpo}"
# table EXPERIMENT [--env ENV] [--seeds SEED...]: runs of a line of the paper table's study (benchmarks/paper_table.py
# EXPERIMENTS: `python -m benchmarks.paper_table --list`), checkpointed every 10k steps (#44, #45: a stop costs at
# most 10k steps, about 5 minutes)
table() {
    python -m benchmarks.paper_table --experiment "$@" --jobs 1
}

# The Table 2 campaign on AWR's recipe (fast path of AWR's data loop): about 45-50 minutes per 1M-step run beside
# the other lane (less where the policy falls early: its evaluations are short), the decisive runs first.
lane1() {
    table awr-recipe+state-weights --seeds 1         # the weights' state part alone
    table awr-recipe+uniform-weights --seeds 3       # behaviour cloning of the buffer on the same recipe
    table awr-recipe-envs --env Walker2d-v5 --seeds 1
}

lane2() {
    table awr-recipe+within-state-weights --seeds 1  # the weights' within-state part alone
    table awr-recipe+shuffled-weights --seeds 1      # the weights' pairing with the actions broken
    table awr-envs --env Walker2d-v5 --seeds 1       # AWR itself beside the recipe, same seed
}

# rows [MESSAGE]: commit the rows as they are now, with every summary written from exactly those rows (the lanes
# go on appending meanwhile: the summaries are written from the staged copy, benchmarks/summaries.py --staged)
rows() {
    git add docs/results
    mapfile -t written < <(python -m benchmarks.summaries --staged | grep '^docs/results/')
    git add -- "${written[@]}"
    git commit -q -m "${1:-Rows}" && git log --oneline -1
}

case "${1:-both}" in
    lane1) lane1 ;;
    lane2) lane2 ;;
    rows) rows "${2:-Rows}" ;;
    both)
        mkdir -p "$CACHE"
        # which machine ran the rows stamped from this commit on: the CPU changes the floating point (the same seed
        # takes another trajectory) and the wall times (bf16 is emulated without AVX512-BF16/AMX)
        [ -f docs/results/machines.csv ] || echo "date,commit,cpu,cores,native_bf16" >docs/results/machines.csv
        echo "$(date -u +%FT%TZ),$(git rev-parse --short HEAD),$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 |
            sed 's/^ *//; s/,/ /g'),$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc),$(grep -qwE 'avx512_bf16|amx_bf16' /proc/cpuinfo && echo yes || echo no)" \
            >>docs/results/machines.csv
        setsid nohup bash "$0" lane1 >>"$CACHE/lane1.log" 2>&1 </dev/null &
        setsid nohup bash "$0" lane2 >>"$CACHE/lane2.log" 2>&1 </dev/null &
        echo "lanes started: tail -f $CACHE/lane1.log $CACHE/lane2.log"
        ;;
    *) echo "usage: $0 [lane1|lane2|both|rows [MESSAGE]]; got ${1@Q}" >&2; exit 2 ;;
esac
