#!/usr/bin/env bash
# The worst-case latency bound of every preset (docs/benchmarks.md, "Worst case"): for each,
# a random compact Astyx model (latency does not depend on the weights: the worst frames fill
# every capacity, and decoding's worst case is timed on crafted head maps), `kpbev bench
# --worst-case` on the Astyx capacities (1 sensor x 1 sweep x 16384 points, 500 boxes) next to
# typical frames 320..330. One markdown row a preset: typical p50 / max, the two worst frames,
# decoding at its worst, the bound (all ms).
# Usage: bash benches/worst-case.sh [--threads 1|2] [--kpbev BIN] [--repeat N]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
THREADS=1
B=target/release/kpbev
REPEAT=3
while [[ $# -gt 0 ]]; do
    case "$1" in
        --threads) THREADS="$2"; shift 2 ;;
        --kpbev) B="$2"; shift 2 ;;
        --repeat) REPEAT="$2"; shift 2 ;;
        *) echo "worst-case.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
[[ -x $B ]] || { echo "worst-case.sh: build the CLI first: cargo build --release -p kpbev --bin kpbev" >&2; exit 2; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
echo "| preset ($THREADS thread(s)) | typical p50 | typical max | spread frame | packed frame | decode+nms worst | bound |"
echo "|---|---|---|---|---|---|---|"
for p in pointpillars-ss pointpillars-ms kppillars-ss kppillars-ms kpbev-ss kpbev-ms kppillarsbev-ss kppillarsbev-ms; do
    "$B" model new --preset "$p" --grid astyx --compact --seed 1 --out "$tmp/m.safetensors" >/dev/null 2>&1
    "$B" bench -q --model "$tmp/m.safetensors" --frames 320..330 --threads "$THREADS" --repeat "$REPEAT" --worst-case > "$tmp/r.txt"
    awk -v p="$p" '
        /^total/ { n++; if (n == 1) { tp50 = $2; tmax = $4 } else if (n == 2) { spread = $4 } else if (n == 3) { packed = $4 } }
        /^decode\+nms at its worst/ { for (i = 1; i <= NF; i++) if ($i == "max") dmax = $(i + 1) }
        /^worst-case bound/ { for (i = 1; i <= NF; i++) if ($i == "ms") { bound = $(i - 1); break } }
        END { printf "| %s | %s | %s | %s | %s | %s | %s |\n", p, tp50, tmax, spread, packed, dmax, bound }
    ' "$tmp/r.txt"
done
