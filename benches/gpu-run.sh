#!/usr/bin/env bash
# The wgpu backend against PyTorch on one GPU, every preset, in one call (issue 17, section 6).
#
# Two halves, because the GPU machine has PyTorch (CUDA) but no Rust and no network:
#   bash benches/gpu-run.sh --prepare
#       here: builds the CLI (release, gpu feature) into gpu-run/bin/kpbev (stripped), copies
#       the Astyx frames it runs into gpu-run/astyx (never committed: gpu-run/ is ignored; the
#       data's licence), and fetches the Vulkan / EGL loader packages into .gl (for a machine
#       whose image lacks libvulkan). Carry gpu-run and .gl to the GPU machine.
#   bash benches/gpu-run.sh [--frames 320..340] [--presets "kpbev-ms ..."] [--sizes "compact paper"]
#                           [--device auto|cuda|cpu] [--python PY] [--out DIR]
#       there (or here on lavapipe, as a check): for every preset and size, a random-weight Astyx
#       model (speed does not depend on the weights), `kpbev bench --backend wgpu` (CNN on the
#       GPU: its total, the plugged backbone's time = upload + execute + readback, and execute
#       alone) and benches/torch_cnn.py (the same model's reference CNN in PyTorch on the device:
#       upload + CNN + readback, and the CNN alone). Writes DIR/table.md (default: $OUT when set,
#       else gpu-run/out) and DIR/raw/ with every report.
# On the GPU machine (device README): unpack .gl first, `for f in .gl/*.deb; do dpkg -x $f /; done;
# ldconfig`, and point Vulkan at the driver (VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/
# nvidia_icd.json) when it finds none. Checked on lavapipe with a small frame count:
#   WGPU_BACKEND=vulkan bash benches/gpu-run.sh --frames 320..322 --presets kpbev-ss --sizes compact
#       --device cpu --python .venv/bin/python
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

FRAMES=320..340
PRESETS="pointpillars-ss pointpillars-ms kppillars-ss kppillars-ms kpbev-ss kpbev-ms kppillarsbev-ss kppillarsbev-ms"
SIZES="compact paper"
DEVICE=auto
PY=python3
OUTDIR="${OUT:-gpu-run/out}"
PREPARE=0
while [[ $# -gt 0 ]]; do
    case "$1" in
        --prepare) PREPARE=1; shift ;;
        --frames) FRAMES="$2"; shift 2 ;;
        --presets) PRESETS="$2"; shift 2 ;;
        --sizes) SIZES="$2"; shift 2 ;;
        --device) DEVICE="$2"; shift 2 ;;
        --python) PY="$2"; shift 2 ;;
        --out) OUTDIR="$2"; shift 2 ;;
        *) echo "gpu-run.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
LO="${FRAMES%..*}"
HI="${FRAMES#*..}"

if [[ $PREPARE == 1 ]]; then
    cargo build --release -p kpbev --bin kpbev
    mkdir -p gpu-run/bin gpu-run/astyx/radar_6455
    strip -o gpu-run/bin/kpbev target/release/kpbev
    src="${KPBEV_DATASETS:-../shared/datasets}/astyx-hires2019"
    [[ -d $src/radar_6455 ]] || { echo "gpu-run.sh: no Astyx data at $src" >&2; exit 2; }
    for ((i = LO; i < HI; i++)); do cp "$(printf '%s/radar_6455/%06d.txt' "$src" "$i")" gpu-run/astyx/radar_6455/; done
    mkdir -p .gl /tmp/kpbev-apt/partial
    o=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/kpbev-apt)
    if apt-get "${o[@]}" update -q >/dev/null && (cd .gl && apt-get "${o[@]}" download libvulkan1 libegl1 libglvnd0 >/dev/null); then
        echo "gpu-run.sh: loaders in .gl: $(ls .gl | tr '\n' ' ')"
    else
        echo "gpu-run.sh: could not fetch the loader packages (only needed where the image has no libvulkan)" >&2
    fi
    du -sh gpu-run .gl
    exit 0
fi

B=gpu-run/bin/kpbev
[[ -x $B ]] || B=target/release/kpbev
[[ -x $B ]] || { echo "gpu-run.sh: no CLI: run bash benches/gpu-run.sh --prepare first" >&2; exit 2; }
DATA=gpu-run/astyx
[[ -d $DATA/radar_6455 ]] || DATA="${KPBEV_DATASETS:-../shared/datasets}/astyx-hires2019"
mkdir -p "$OUTDIR/raw"
export PYTHONPATH="$PWD/train${PYTHONPATH:+:$PYTHONPATH}"
table="$OUTDIR/table.md"
{
    echo "| preset | size | wgpu total p50 | wgpu CNN (upload + execute + readback) p50 | wgpu execute p50 | torch frame p50 | torch CNN p50 | CNN frame ratio wgpu / torch |"
    echo "|---|---|---|---|---|---|---|---|"
} > "$table"
for p in $PRESETS; do
    for size in $SIZES; do
        m="$OUTDIR/raw/$p-$size.safetensors"
        flags=()
        [[ $size == compact ]] && flags+=(--compact)
        "$B" model new --preset "$p" --grid astyx --seed 1 "${flags[@]}" --out "$m" >/dev/null 2>&1
        "$B" bench -q --model "$m" --astyx "$DATA" --frames "$FRAMES" --backend wgpu > "$OUTDIR/raw/$p-$size.wgpu.txt"
        "$PY" benches/torch_cnn.py --model "$m" --astyx "$DATA" --frames "$FRAMES" --device "$DEVICE" > "$OUTDIR/raw/$p-$size.torch.json"
        read -r total cnn exec < <(awk '/^total/ {t = $2} /^backbone\+fpn/ {c = $2} /^execute\+wait/ {e = $2} END {print t, c, e}' "$OUTDIR/raw/$p-$size.wgpu.txt")
        read -r tframe tcnn dev < <("$PY" -c '
import json, sys
r = json.load(open(sys.argv[1]))
print("%.3f %.3f %s" % (r["frame_ms_p50"], r["cnn_ms_p50"], (r["gpu"] or r["device"]).replace(" ", "_")))' "$OUTDIR/raw/$p-$size.torch.json")
        [[ -n $total && -n $cnn && -n $tframe ]] || { echo "gpu-run.sh: $p $size: no timing parsed (see $OUTDIR/raw)" >&2; exit 1; }
        ratio=$(awk -v a="$cnn" -v b="$tframe" 'BEGIN {printf "%.2f", (b > 0 ? a / b : 0)}')
        echo "| $p | $size | $total | $cnn | $exec | $tframe | $tcnn | $ratio |" >> "$table"
        rm -f "$m"
    done
done
head -n 1 "$OUTDIR/raw/"*.wgpu.txt | grep -m1 "backend wgpu" > "$OUTDIR/adapter.txt" || true
echo "adapter: $(cat "$OUTDIR/adapter.txt" 2>/dev/null); torch device: ${dev:-?}; frames $FRAMES; ms" | tee -a "$table"
cat "$table"
