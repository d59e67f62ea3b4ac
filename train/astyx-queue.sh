#!/usr/bin/env bash
# Trains Astyx presets (compact backbone) one after another, each in a resumable run folder
# $KPBEV_RUNS/<preset>-s<seed> (default ~/kpbev-runs, outside the checkout), at nice 19 so that
# builds keep the CPU, with the val car AP of every epoch measured by the Rust core
# (target/release/kpbev, built first) and the best epoch kept as best.safetensors; a finished
# run's record goes to ../models/runs (kpbev_train.record; $KPBEV_RECORDS elsewhere), to be committed.
# A finished run of the schedule asked for (its folder's or its record's summary.json: all
# epochs done) is skipped, an interrupted one resumes from its last epoch's checkpoint. Start
# one queue per core for two runs side by side.
# Usage: bash train/astyx-queue.sh [--epochs N] [--threads T] PRESET:SEED ...
#   e.g. nohup bash train/astyx-queue.sh --epochs 60 kpbev-ms:0 kpbev-ss:0 > ~/kpbev-runs/q1.log 2>&1 &
set -euo pipefail
# The whole script is one block, read before it runs: editing the file while a queue runs
# (e.g. a git checkout) cannot change what that queue does next.
{

cd "$(dirname "${BASH_SOURCE[0]}")"
RUNS="${KPBEV_RUNS:-$HOME/kpbev-runs}"
RECORDS="${KPBEV_RECORDS:-../models/runs}"
EPOCHS=60
THREADS=1
while [[ $# -gt 0 ]]; do
    case "$1" in
        --epochs) EPOCHS="$2"; shift 2 ;;
        --threads) THREADS="$2"; shift 2 ;;
        *) break ;;
    esac
done
[[ -x ../target/release/kpbev ]] || { echo "astyx-queue: build the CLI first: cargo build --release -p kpbev" >&2; exit 2; }
mkdir -p "$RUNS/bin"
# The runs measure with a copy of the CLI named by its content, so neither a rebuild of target/
# nor another queue started after one can swap the binary under a running run.
cli="$RUNS/bin/kpbev-$(sha256sum ../target/release/kpbev | cut -c1-16)"
[[ -x "$cli" ]] || { cp ../target/release/kpbev "$cli.new.$$" && mv "$cli.new.$$" "$cli"; }
export KPBEV_CLI="$cli"
echo "astyx-queue: measuring with $cli"
for job in "$@"; do
    preset="${job%%:*}"
    seed="${job##*:}"
    out="$RUNS/$preset-s$seed"
    done_in=""
    for summary in "$out/summary.json" "$RECORDS/$preset-s$seed/summary.json"; do
        if [[ -f "$summary" ]] && ../.venv/bin/python -c "import json,sys; s=json.load(open(sys.argv[1])); sys.exit(not s['epochs_done'] == s['epochs'] == int(sys.argv[2]))" "$summary" "$EPOCHS"; then
            done_in="$summary"
            break
        fi
    done
    if [[ -n "$done_in" ]]; then
        echo "astyx-queue: $preset seed $seed ($EPOCHS epochs) is done: $done_in"
        # Finished, but stopped before its record was written: write it now.
        if [[ "$done_in" == "$out/summary.json" ]] && ! cmp -s "$out/summary.json" "$RECORDS/$preset-s$seed/summary.json"; then
            ../.venv/bin/python -m kpbev_train.record "$out" --records "$RECORDS"
        fi
        continue
    fi
    echo "astyx-queue: $preset seed $seed -> $out ($(date -u +%FT%TZ))"
    nice -n 19 ../.venv/bin/python -m kpbev_train.train --preset "$preset" --compact --epochs "$EPOCHS" \
        --batch 4 --lr 2e-3 --threads "$THREADS" --val-limit 20 --val-ap --seed "$seed" \
        --out "$out" --resume --export "$out/$preset.safetensors"
    ../.venv/bin/python -m kpbev_train.record "$out" --records "$RECORDS"
done
echo "astyx-queue: all done ($(date -u +%FT%TZ))"
exit
}
