#!/usr/bin/env bash
# Creates .venv (repository root) with the pinned nuScenes devkit, for the evaluator's
# cross-check (tests/devkit/crosscheck.py, run by the integration test `eval_devkit`).
# Idempotent: a .venv that already has exactly these versions is left alone.
# Usage: bash scripts/devkit-venv.sh   (PYTHON=python3.11 to choose the interpreter)
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."

PYTHON="${PYTHON:-python3}"
VENV=.venv
DEVKIT_VERSION=1.2.0

# Every package pinned (the devkit's own requirements are open ranges), so the numpy whose
# interp / sum semantics the evaluator reproduces is the one the cross-check runs against.
PINS=(
    "nuscenes-devkit==${DEVKIT_VERSION}"
    cachetools==8.0.5
    cloudpickle==3.1.3
    contourpy==1.3.3
    cycler==0.12.1
    descartes==1.1.0
    fire==0.7.1
    fonttools==4.69.1
    joblib==1.6.0
    kiwisolver==1.5.1
    matplotlib==3.11.2
    narwhals==2.31.0
    numpy==1.26.4
    opencv-python-headless==4.11.0.86
    packaging==26.4
    parameterized==0.9.0
    pillow==13.0.0
    pycocotools==2.0.11
    pyparsing==3.3.3
    pyquaternion==0.9.9
    python-dateutil==4.0.0
    scikit-learn==1.9.1
    scipy==1.17.1
    shapely==2.0.7
    termcolor==3.4.0
    threadpoolctl==3.8.0
    tqdm==4.70.1
    tzdata==2026.6
)

check() {
    "$VENV/bin/python" scripts/venv-pins.py devkit-venv nuscenes.eval.detection.algo "${PINS[@]}"
}

if [[ -x "$VENV/bin/python" ]] && check >/dev/null 2>&1; then
    echo "devkit-venv: $VENV already has nuscenes-devkit ${DEVKIT_VERSION} and its pinned deps"
    exit 0
fi

start="$(date +%s)"
if [[ ! -x "$VENV/bin/python" ]]; then
    "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --disable-pip-version-check --no-input -q "${PINS[@]}"
check
echo "devkit-venv: installed nuscenes-devkit ${DEVKIT_VERSION} into $VENV in $(($(date +%s) - start)) s"
