#!/usr/bin/env bash
# Creates .venv-bench (repository root) for benches/compare.py: the PyTorch reference's torch
# plus ONNX Runtime and the onnx package its exporter needs. Separate from .venv on purpose:
# onnx's deps want numpy 2, while the devkit cross-check pins numpy 1.26.4.
# Not part of CI (the comparison is a benchmark, run by hand). Idempotent.
# Usage: bash scripts/bench-venv.sh   (PYTHON=python3.11 to choose the interpreter)
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."

PYTHON="${PYTHON:-python3}"
VENV=.venv-bench
PINS=(
    torch==2.15.0
    numpy==2.4.6
    tqdm==4.70.1
    onnx==1.23.2
    onnxruntime==1.30.0
)

check() {
    "$VENV/bin/python" scripts/venv-pins.py bench-venv torch "${PINS[@]}"
}

if [[ -x "$VENV/bin/python" ]] && check >/dev/null 2>&1; then
    echo "bench-venv: $VENV already has ${PINS[*]}"
    exit 0
fi
start="$(date +%s)"
[[ -x "$VENV/bin/python" ]] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install --disable-pip-version-check --no-input -q "${PINS[@]}"
check
echo "bench-venv: installed ${PINS[*]} into $VENV in $(($(date +%s) - start)) s"
