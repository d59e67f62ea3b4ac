#!/usr/bin/env bash
# All eight presets with the compact and the paper backbone, trained on one CUDA GPU inside a
# time budget (default 12 minutes), exported, with a JSON summary (train/kpbev_train/gpu_all.py).
# Builds the Rust CLI first when cargo is at hand, so that every epoch's val car AP is measured
# by the core and the best epoch is shipped. `--smoke`: one step per preset on the CPU.
# Usage: bash train/gpu-all.sh [--minutes 12] [--out DIR] [--smoke]
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")"
PY="${PYTHON:-../.venv/bin/python}"
[[ -x "$PY" ]] || PY=python3
if [[ " $* " != *" --smoke "* ]] && command -v cargo >/dev/null && [[ ! -x ../target/release/kpbev ]]; then
    (cd .. && cargo build --release -p kpbev --bin kpbev)
fi
exec "$PY" -m kpbev_train.gpu_all "$@"
