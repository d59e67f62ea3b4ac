#!/usr/bin/env bash
# Adds the PyTorch reference's packages (train/) to .venv (repository root): a pinned torch
# from PyPI (its Linux wheel brings the CUDA libraries, a few GB; it runs on CPU and CUDA),
# pytest and the numpy/tqdm pins shared with scripts/devkit-venv.sh.
# Idempotent, and only ever adds: an existing .venv (e.g. the devkit's) is never recreated,
# and a .venv that already has these versions is left alone.
# Usage: bash scripts/train-venv.sh   (PYTHON=python3.11 to choose the interpreter)
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."

PYTHON="${PYTHON:-python3}"
VENV=.venv

# numpy and tqdm carry the same pins as scripts/devkit-venv.sh, so the two scripts agree.
PINS=(
    torch==2.15.0
    numpy==1.26.4
    tqdm==4.70.1
    pytest==9.2.0
)

check() {
    "$VENV/bin/python" scripts/venv-pins.py train-venv torch "${PINS[@]}"
}

if [[ -x "$VENV/bin/python" ]] && check >/dev/null 2>&1; then
    echo "train-venv: $VENV already has ${PINS[*]}"
    exit 0
fi

start="$(date +%s)"
if [[ ! -x "$VENV/bin/python" ]]; then
    "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --disable-pip-version-check --no-input -q "${PINS[@]}"
check
echo "train-venv: installed ${PINS[*]} into $VENV in $(($(date +%s) - start)) s"
