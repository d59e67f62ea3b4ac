#!/usr/bin/env bash
# Builds the no_std link check (nostd-check/src/main.rs): kpbev-core inside a `#![no_std]`,
# `#![no_main]` binary with panic = "abort" and its own panic handler.
#
#   preferred: cargo build --release --target thumbv7em-none-eabihf   (a bare target: no std
#              exists for it, so none can sneak in; the target is added with rustup if missing)
#   fallback:  cargo rustc --release -- -C link-arg=-nostartfiles -C link-arg=-lc
#              (host target, only when rustup cannot add the bare one, e.g. no network)
#
# Override the target with NOSTD_TARGET=<triple> (any *-none-* target), or NOSTD_TARGET=host to
# force the fallback. Exits non-zero on failure.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")"

target="${NOSTD_TARGET:-thumbv7em-none-eabihf}"

have_target() {
    rustup target list --installed 2>/dev/null | grep -qx "$1"
}

if [[ "$target" == host ]]; then
    target=""
elif ! have_target "$target"; then
    # Any other installed bare target does as well.
    other="$(rustup target list --installed 2>/dev/null | grep -E -- '-none(-|$)' | head -n 1 || true)"
    if [[ -n "$other" && -z "${NOSTD_TARGET:-}" ]]; then
        target="$other"
    elif ! rustup target add "$target"; then
        echo "nostd-check: cannot install $target; falling back to the host target with -nostartfiles" >&2
        target=""
    fi
fi

if [[ -n "$target" ]]; then
    echo "nostd-check: cargo build --release --target $target"
    cargo build --release --target "$target"
    bin="target/$target/release/kpbev-nostd-check"
else
    echo "nostd-check: cargo rustc --release -- -C link-arg=-nostartfiles -C link-arg=-lc"
    cargo rustc --release -- -C link-arg=-nostartfiles -C link-arg=-lc
    bin="target/release/kpbev-nostd-check"
fi

if [[ ! -s "$bin" ]]; then
    echo "nostd-check: expected binary $bin is missing" >&2
    exit 1
fi

# The detector must really be in there: a binary of a few hundred bytes means the code was
# optimised away (the check would prove nothing).
text_bytes="$(size -A "$bin" 2>/dev/null | awk '$1 == ".text" { print $2 }' || true)"
if [[ -n "$text_bytes" ]]; then
    echo "nostd-check: $bin .text = $text_bytes bytes"
    if (( text_bytes < 16384 )); then
        echo "nostd-check: .text is only $text_bytes bytes: the detector was not linked in" >&2
        exit 1
    fi
else
    echo "nostd-check: built $bin ($(wc -c <"$bin") bytes; 'size' unavailable, .text not checked)"
fi
echo "nostd-check: ok"
