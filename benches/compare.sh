#!/usr/bin/env bash
# One command for issue 7's comparison: builds `kpbev` for this CPU (-C target-cpu=native,
# into target/native), makes .venv-bench (torch, onnx, onnxruntime; scripts/bench-venv.sh) and
# runs benches/compare.py on the same model and frames for the core, PyTorch eager and ONNX
# Runtime, and tract (benches/tract-peer, built here for this CPU too). The last line: `speedup vs
# pytorch: X.XX, vs onnxruntime: Y.YY, vs core + onnxruntime CNN: Z.ZZ, vs core + tract CNN: W.WW`
# (Z and W, the headline: the core's own pipeline with only the CNN on ORT or tract).
# Usage: bash benches/compare.sh [--model M] [--frames A..B] [--repeat N] [--threads 1|2]
#        [--nuscenes-files DIR]   (real nuScenes radar files as 5 radars x 5 sweeps instead of Astyx)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
RUSTFLAGS="-C target-cpu=native" CARGO_TARGET_DIR=target/native cargo build --release --bin kpbev >&2
(cd benches/tract-peer && RUSTFLAGS="-C target-cpu=native" cargo build --release --locked) >&2
bash scripts/bench-venv.sh >&2
exec .venv-bench/bin/python benches/compare.py --kpbev target/native/release/kpbev \
    --tract benches/tract-peer/target/release/kpbev-tract-peer "$@"
