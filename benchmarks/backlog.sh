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
# twice, and a command's other runs go on meanwhile), so each 1M-step command below is listed in both lanes:
# lane 1: the suite's FRPO Hopper-v5 seeds 0-2 in float32 (#43: their bf16 rows rounded Q and V), AWR itself on its
#         recipe (#45's run (a)), then #45's runs (b) and (c), then the 1M-step per-state runs on Walker2d-v5 (#44)
#         and the zoo's SAC beside them, then Hopper-v5's;
# lane 2: the suite's seed 1 beside lane 1's (lane 1 takes the other two, #43 first), #45's run (c) and (b)'s
#         seed 3 beside lane 1's (b), then the 1M-step per-state runs on Hopper-v5, seeds 2 and 3 (#44; seed 1
#         exists), the zoo's SAC beside them, then Walker2d-v5's;
# both, last (#44, item 3): FRPO on HalfCheetah-v5, then SAC's seeds 2-3.
# The finished issues' steps (the paper mode's table, the stability study, the suite's SAC and TD3, the offline
# protocol: all their rows are in) are in git history (benchmarks/backlog.sh before issue #44).
# A lane stops at the first step that fails (its log says which); the other goes on.
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE="${SB3_FRPO_CACHE:-$HOME/.cache/sb3-frpo}"
# suite_float32 SEED...: the suite's rows that ran in bf16 (#43), again in float32: the suite's own command, its
# decided setting (a seed that the other lane runs is waited for)
suite_float32() {
    python -m benchmarks.suite --suite mujoco-100k --setting decided --learners frpo --envs Hopper-v5 --seeds "$@" \
        --jobs 1
}

# table EXPERIMENT [--env ENV] [--seeds SEED...]: runs of a line of the paper table's study (benchmarks/paper_table.py
# EXPERIMENTS: `python -m benchmarks.paper_table --list`), checkpointed every 10k steps (#44, #45: a stop costs at
# most 10k steps, about 5 minutes)
table() {
    python -m benchmarks.paper_table --experiment "$@" --jobs 1
}

# if a lane would otherwise sit idle (#44, item 3)
spare() {
    table per-state --env HalfCheetah-v5 --seeds 1 2 3
    table sac --env Hopper-v5 --seeds 2 3
    table sac --env Walker2d-v5 --seeds 2 3
}

lane1() {
    suite_float32 0 1 2
    table awr # (a): AWR itself, cheap; it decides how to read the others
    # (b) seed 1 here while lane 2 runs (c), then (b)'s other seeds: about 2.4 hours each beside another run, so
    # each ends inside the 3-hour session that starts it (the checkpoints survived the gap between sessions once in
    # six, 2026-12-22: a 6-hour per-state run is lost whole where they do not)
    table awr-recipe --seeds 1
    table awr-recipe --seeds 2
    table awr-recipe+td-lambda
    table awr-recipe --seeds 3
    table per-state --env Walker2d-v5 --seeds 1 2 3
    table sac --env Walker2d-v5 --seeds 1
    table per-state --env Hopper-v5 --seeds 2 3
    table sac --env Hopper-v5 --seeds 1
    spare
}

lane2() {
    suite_float32 1 # seed 1 of the suite's three 1-hour runs, beside lane 1's (#43 first)
    table awr-recipe+td-lambda # (c) beside lane 1's (b) seed 1 (#45 before #44: its runs end inside a session)
    table awr-recipe --seeds 3
    table per-state --env Hopper-v5 --seeds 2 3
    table sac --env Hopper-v5 --seeds 1
    table per-state --env Walker2d-v5 --seeds 1 2 3
    table sac --env Walker2d-v5 --seeds 1
    spare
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
