#!/usr/bin/env bash
# Every long run still to go, in two lanes of one learning run each (this machine's two cores), in the order the
# issues need them. Each step is resumable (benchmarks/runner.py: checkpoints outside the repository, finished runs
# skipped, rows never duplicated), so after a stop the same command continues where the lanes were:
#
#     bash benchmarks/backlog.sh            # both lanes in the background, logs in $SB3_FRPO_RUNS/.. (lane1.log, lane2.log)
#     bash benchmarks/backlog.sh lane1      # one lane in the foreground
#
# The lanes share the runs both list (the runner's claim: a run another process is running is waited for, not run
# twice), so what gates the most (the stability study, then the suite) is run on both cores:
# lane 1: the paper table (issue #23) and its investigation, then with lane 2 the stability study, its confirmation
#         and the suite's FRPO and SAC (#24), then the offline datasets and the offline protocol (#26);
# lane 2: the stability study (#24), its confirmation on Walker2d-v5 and the MuJoCo 100k suite's FRPO and SAC with
#         lane 1, then the per-state 1M-step run with the study's setting (#23), then with lane 1 the offline protocol
#         once lane 1 has built its datasets;
# both, last: the suite's TD3 (context, two seeds), then the offline steps: their runs are all in (#26, 1e7439a), so
#         they only check that, but on a machine without ~/.cache/sb3-frpo lane 1 first rebuilds the datasets (32
#         minutes), which is why they come after the runs still to go.
# A lane stops at the first step that fails (its log says which); the other goes on.
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE="${SB3_FRPO_CACHE:-$HOME/.cache/sb3-frpo}"
DATA="${SB3_FRPO_DATA:-$CACHE/data/d4rl}"
INV=docs/results/paper_table_investigation

study() {
    python benchmarks/stability.py --env Hopper-v5 --seeds 0 1 2 \
        --variants base target layernorm target+mean1e-2 target+mean5e-2 target+act polyak --jobs 1
    python benchmarks/stability.py --confirm --jobs 1
    python benchmarks/suite.py --suite mujoco-100k --setting decided --learners frpo sac --jobs 1
}

# TD3, the suite's context (two seeds), after what the issues' "done when" needs (the suite's FRPO and SAC, the
# per-state 1M-step run, the offline protocol)
context() {
    python benchmarks/suite.py --suite mujoco-100k --setting decided --jobs 1
}

# The offline datasets, outside the repository, by D4RL's recipe (benchmarks/offline_datasets.py: the expert is the
# behaviour run's best checkpoint, the medium the earlier one nearest a third of its return). The two checkpoints and
# the run's rows are kept in benchmarks/behaviour_policies/ (committed), so once they are there a new machine rebuilds
# medium, expert and medium-expert from them in minutes; only medium-replay needs the run's replay buffer. The
# behaviour run (80 minutes on the first machine, about 3 hours on the second) resumes from its last checkpoint.
POLICIES=benchmarks/behaviour_policies
offline_data() {
    local from csv keep=()
    if [ -f "$CACHE/behaviour/Hopper-v5-sac-seed0-replay.pkl" ]; then
        from="$CACHE/behaviour" csv="$CACHE/behaviour.csv"
        [ -f "$POLICIES/behaviour.csv" ] || keep=(--keep-checkpoints "$POLICIES")
    elif [ -f "$POLICIES/behaviour.csv" ]; then
        from="$POLICIES" csv="$POLICIES/behaviour.csv"
    else
        python benchmarks/behaviour.py --env Hopper-v5 --steps 300000 --checkpoint-freq 20000 --seed 0 \
            --out "$CACHE/behaviour" --csv "$CACHE/behaviour.csv"
        from="$CACHE/behaviour" csv="$CACHE/behaviour.csv" keep=(--keep-checkpoints "$POLICIES")
    fi
    [ -f "$CACHE/offline_datasets.md" ] ||
        python benchmarks/offline_datasets.py --env Hopper-v5 --seed 0 --medium-step auto --expert-step auto \
            --steps 1000000 --behaviour-dir "$from" --behaviour-csv "$csv" "${keep[@]}" --out "$DATA" \
            --summary "$CACHE/offline_datasets.md"
    # the same data as the committed summary's when each dataset's checksum (the last column) is in it; said only
    local sum
    for sum in $(grep -o '`[0-9a-f]\{16\}`' "$CACHE/offline_datasets.md"); do
        if grep -qF "$sum" docs/results/offline_protocol/datasets.md 2>/dev/null; then
            echo "offline datasets: $sum as in docs/results/offline_protocol/datasets.md"
        else
            echo "offline datasets: $sum not in docs/results/offline_protocol/datasets.md (commit $CACHE/offline_datasets.md there)"
        fi
    done
}

offline() {
    python benchmarks/offline_protocol.py --datasets medium medium-expert --learners frpo:reverse_kl frpo:kl iql \
        --seeds 1 2 3 --jobs 1 --data-dir "$DATA"
    python benchmarks/offline_protocol.py --datasets medium-expert --seeds 1 2 3 --jobs 1 --data-dir "$DATA" \
        --learners frpo:reverse_kl+layernorm frpo:reverse_kl+cap20 frpo:reverse_kl+auto-margin+cap20
    # the defaults' rule: the best variant that passed on medium-expert, on medium (nothing if none passed)
    python benchmarks/offline_protocol.py --confirm --seeds 1 2 3 --jobs 1 --data-dir "$DATA"
    python benchmarks/offline_protocol.py --datasets medium medium-expert --learners td3bc --seeds 1 --jobs 1 \
        --data-dir "$DATA"
}

lane1() {
    python benchmarks/paper_table.py --mode paper --seeds 1 2 3 --jobs 1
    python benchmarks/paper_table.py --mode paper --seeds 1 --steps 300000 --label fixed-std \
        --extra-kwargs '{"policy_kwargs": {"fixed_std": 0.4}}' --out "$INV" --jobs 1
    python benchmarks/paper_table.py --mode paper --seeds 1 --steps 300000 --label adv-none \
        --extra-kwargs '{"advantage_normalization": "none"}' --out "$INV" --jobs 1
    python benchmarks/paper_table.py --mode paper --seeds 1 --steps 300000 --label awr-loop \
        --extra-kwargs '{"train_freq": 2048, "gradient_steps": 1000, "buffer_size": 50000}' --out "$INV" --jobs 1
    # AWR's data loop at the paper's budget, beside the table's own runs (the investigation's best at 300k)
    python benchmarks/paper_table.py --mode paper --seeds 1 --label awr-loop \
        --extra-kwargs '{"train_freq": 2048, "gradient_steps": 1000, "buffer_size": 50000}' --jobs 1
    # AWR's data loop with AWR's fixed σ (the loop's learned σ fell to 0.11 by 850k), one seed to 300k
    python benchmarks/paper_table.py --mode paper --seeds 1 --steps 300000 --label awr-loop+fixed-std \
        --extra-kwargs '{"train_freq": 2048, "gradient_steps": 1000, "buffer_size": 50000, "policy_kwargs": {"fixed_std": 0.4}}' \
        --out "$INV" --jobs 1
    study
    context
    offline_data
    offline
}

lane2() {
    study
    python benchmarks/paper_table.py --mode per-state --seeds 1 --per-state-setting decided --jobs 1
    context
    if [ -f "$CACHE/offline_datasets.md" ]; then offline; else echo "offline protocol: lane 1 builds the datasets first"; fi
}

case "${1:-both}" in
    lane1) lane1 ;;
    lane2) lane2 ;;
    both)
        mkdir -p "$CACHE"
        # which machine ran the rows stamped from this commit on: the CPU changes the floating point (the same seed
        # takes another trajectory) and the wall times (bf16 is emulated without AVX512-BF16/AMX)
        [ -f docs/results/machines.csv ] || echo "date,commit,cpu,cores,native_bf16" >docs/results/machines.csv
        echo "$(date -u +%FT%TZ),$(git rev-parse --short HEAD),$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 |
            sed 's/^ *//; s/,/ /g'),$(nproc),$(grep -qwE 'avx512_bf16|amx_bf16' /proc/cpuinfo && echo yes || echo no)" \
            >>docs/results/machines.csv
        setsid nohup bash "$0" lane1 >>"$CACHE/lane1.log" 2>&1 </dev/null &
        setsid nohup bash "$0" lane2 >>"$CACHE/lane2.log" 2>&1 </dev/null &
        echo "lanes started: tail -f $CACHE/lane1.log $CACHE/lane2.log"
        ;;
    *) echo "usage: $0 [lane1|lane2|both]; got ${1@Q}" >&2; exit 2 ;;
esac
