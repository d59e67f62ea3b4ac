#!/usr/bin/env bash
# The C API end to end (scripts/test runs it as the "c api" step):
#   1. builds the release library and the kpbev CLI (cargo build --release --workspace),
#   2. takes the committed tiny model tests/fixtures/model-v1.safetensors (kppillarsbev-ms with
#      8-channel layers on a reduced Astyx grid, f16: every layer kind, a few ms a frame),
#   3. configures and builds the CMake project examples/c into target/c-build (every program
#      against the static and the shared library, -Wall -Wextra -Wpedantic -Werror),
#   4. runs every program through ctest: detect and detect_cpp on 5 Astyx frames, bench on 10,
#      test_status, test_noalloc (100 frames, zero heap),
#   5. runs detect (2 frames) and test_status under valgrind memcheck: no errors, no leaks,
#      then the soak: 10,000 frames, no memory growth, arena bound, bit-identical replay,
#   6. installs into target/c-install and builds a downstream project with find_package, one
#      with add_subdirectory (prebuilt library from KPBEV_LIB_DIR), and one with pkg-config,
#   7. compiles and runs the complete minimal example of docs/c-api.md.
# Needs cargo, cmake (>= 3.16), a C and a C++ compiler, valgrind, pkg-config. Astyx frames come
# from ../shared/datasets (or KPBEV_ASTYX_DIR); without them the frame programs print why they
# skip. Exits non-zero on the first failure.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"

target="${CARGO_TARGET_DIR:-$root/target}"
build="$target/c-build"
install="$target/c-install"
model="$target/c-test-model.safetensors"
astyx="${KPBEV_ASTYX_DIR:-$root/../shared/datasets/astyx-hires2019/radar_6455}"
jobs="$(nproc 2>/dev/null || echo 2)"
t0="$(date +%s)"

say() { echo "--- c api ($(($(date +%s) - t0)) s): $*"; }

for tool in cargo cmake cc c++ valgrind pkg-config; do
    if ! command -v "$tool" >/dev/null 2>&1; then
        echo "run-tests.sh: $tool is not installed (CI installs cmake, valgrind, g++, pkg-config via .ci/run)" >&2
        exit 1
    fi
done
if [[ -d "$astyx" ]]; then
    say "Astyx frames from $astyx"
else
    say "warning: $astyx is absent: the frame programs will print that they skip"
fi

# The whole workspace's libraries and binaries (the C library and the kpbev CLI among them): the
# artifacts scripts/test's release build made, so nothing is compiled again there. Building
# `-p kpbev-ffi` alone unifies other features and compiled the dependency tree a second time
# (348 s of a clean .ci/run here, 2026-12-20).
say "cargo build --release --workspace (the C library and the kpbev CLI)"
cargo build --release --workspace

say "model: tests/fixtures/model-v1.safetensors"
cp tests/fixtures/model-v1.safetensors "$model"

say "configure and build $build"
cmake -S examples/c -B "$build" \
    -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DKPBEV_TEST_MODEL="$model" \
    -DKPBEV_ASTYX_DIR="$astyx" \
    -DKPBEV_CARGO_TARGET_DIR="$target" \
    -DKPBEV_CARGO_BUILD_ARGS=--workspace \
    -DCMAKE_INSTALL_PREFIX="$install"
cmake --build "$build" -j "$jobs"
for f in kpbev.pc kpbevConfig.cmake kpbevConfigVersion.cmake; do
    [[ -s "$build/$f" ]] || { echo "run-tests.sh: the build did not emit $f" >&2; exit 1; }
done

say "ctest: every program, static and shared"
(cd "$build" && ctest --output-on-failure -j "$jobs")

memcheck=(valgrind --error-exitcode=1 --leak-check=full)
say "valgrind memcheck: detect (2 frames)"
"${memcheck[@]}" "$build/detect" "$model" "$astyx" 0 2
say "valgrind memcheck: test_status (WGPU_BACKEND=gl: no adapter, the unavailable path)"
WGPU_BACKEND=gl "${memcheck[@]}" "$build/test_status" "$model"
say "soak: 10,000 frames through the C API"
"$build/soak" "$model" "$astyx" 10000

say "ASan + UBSan: test_status and detect built with -fsanitize=address,undefined"
san="$target/c-sanitize"
mkdir -p "$san"
for prog in test_status detect; do
    cc -std=c99 -Wall -Wextra -Wpedantic -Werror -g -O1 -fno-omit-frame-pointer -fsanitize=address,undefined \
        -fno-sanitize-recover=all -Iinclude -Iexamples/c "examples/c/$prog.c" \
        "$target/release/libkpbev_ffi.a" -lpthread -ldl -lm -o "$san/$prog"
done
WGPU_BACKEND=gl ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 "$san/test_status" "$model"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 "$san/detect" "$model" "$astyx" 0 2 >/dev/null

say "install into $install"
rm -rf "$install"
cmake --install "$build"
for f in include/kpbev.h lib/libkpbev_ffi.a lib/libkpbev_ffi.so lib/cmake/kpbev/kpbevConfig.cmake \
    lib/cmake/kpbev/kpbevConfigVersion.cmake lib/pkgconfig/kpbev.pc; do
    [[ -s "$install/$f" ]] || { echo "run-tests.sh: the install lacks $f" >&2; exit 1; }
done

say "downstream project: find_package(kpbev)"
cmake -S examples/c/consumer -B "$target/c-consumer-find" -DKPBEV_CONSUMER_MODE=find_package \
    -DCMAKE_PREFIX_PATH="$install"
cmake --build "$target/c-consumer-find" -j "$jobs"
"$target/c-consumer-find/consumer_static" "$model" "$astyx" 0 1
"$target/c-consumer-find/consumer_shared" "$model" "$astyx" 0 1

say "downstream project: add_subdirectory(examples/c) with a prebuilt KPBEV_LIB_DIR"
cmake -S examples/c/consumer -B "$target/c-consumer-subdir" -DKPBEV_CONSUMER_MODE=add_subdirectory \
    -DKPBEV_LIB_DIR="$target/release"
cmake --build "$target/c-consumer-subdir" -j "$jobs"
"$target/c-consumer-subdir/consumer_static" "$model" "$astyx" 0 1
"$target/c-consumer-subdir/consumer_shared" "$model" "$astyx" 0 1

say "downstream build: pkg-config kpbev"
export PKG_CONFIG_PATH="$install/lib/pkgconfig"
pkg-config --exists --print-errors "kpbev >= 0.1"
read -r -a pc_cflags <<<"$(pkg-config --cflags kpbev)"
read -r -a pc_libs <<<"$(pkg-config --libs kpbev)"
cc -std=c99 -Wall -Wextra -Wpedantic -Werror "${pc_cflags[@]}" -Iexamples/c examples/c/detect.c \
    -o "$build/detect_pkgconfig" "${pc_libs[@]}" -Wl,-rpath,"$install/lib" -lm
"$build/detect_pkgconfig" "$model" "$astyx" 0 1

say "the complete minimal example of docs/c-api.md (pkg-config build)"
awk '/^## A complete minimal example/ { f = 1 } f && /^```c$/ { p = 1; next } p && /^```$/ { exit } p' \
    docs/c-api.md >"$build/minimal.c"
[[ -s "$build/minimal.c" ]] || { echo "run-tests.sh: no example found in docs/c-api.md" >&2; exit 1; }
cc -std=c99 -Wall -Wextra -Wpedantic -Werror "${pc_cflags[@]}" "$build/minimal.c" -o "$build/minimal" \
    "${pc_libs[@]}" -Wl,-rpath,"$install/lib"
"$build/minimal" "$model"

say "all C API checks passed"
