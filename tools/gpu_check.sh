#!/usr/bin/env bash
# gpu_check.sh -- the one command to run when a machine with a GPU is lent: builds insitu in
# its own folder, says which OpenGL renderer EGL found, runs the whole CTest suite on it, then
# the paper-scene benchmark (every mode and preset against the reference renderer) and the
# far-field one, and prints where the CSVs are.
#
# Usage: tools/gpu_check.sh [QUICK]
#   QUICK  "quick": the benchmarks' reduced scenes (a minute or two) instead of the full ones
#          (the full paper scene's reference image takes a few minutes on 16 cores; it is kept
#          in $BUILD/gpu_ref_paper.bin for the next run, keyed by scene and reference version)
# Environment: BUILD (default build-gpu, under the repository), JOBS (default: the CPU count),
#              INSITU_EGL_DEVICE (which EGL device: the library's own variable),
#              ALLOW_SOFTWARE=1 to run on llvmpipe anyway (otherwise a software renderer
#              fails the check: it would test nothing the CI does not).
# Exit status: 0 when the suite and the benchmarks pass on a GPU.
#
# What the GPU runs that CI cannot: the 4,000,000-iteration loop budget a pass (llvmpipe gets
# 65535 / 16; particles.multipass and farfield.ordering_grid_slab pin llvmpipe's budget with
# insitu__renderer_set_budget so that they resume rays on a GPU too), the hardware texture
# filter's fixed-point weights (balanced and draft), and the persistent-mapped uploads with
# explicit flushes (GL_MAP_FLUSH_EXPLICIT_BIT), which llvmpipe does not take. The accuracy
# bounds are 2x what each case measures on llvmpipe (README "What the accuracy tests hold"): a
# GPU whose filtering or float rounding differs may exceed one; such a failure says by how much
# (got, bound, figure) and is worth reading before it is waved through.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
root=$(pwd)
build=${BUILD:-$root/build-gpu}
jobs=${JOBS:-$(nproc)}
quick=${1:-}

echo "== gpu_check: configure and build in $build"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo >"$build.configure.log" 2>&1 ||
    { tail -30 "$build.configure.log" >&2; exit 1; }
cmake --build "$build" -j"$jobs" >"$build.build.log" 2>&1 || { tail -40 "$build.build.log" >&2; exit 1; }

# which renderer: the first GL test prints "GL: <renderer> (<platform> platform)"
gl_line=$("$build/tests/test_render" orientation 2>&1 | grep -m1 '^GL: ' || true)
echo "== gpu_check: ${gl_line:-no GL renderer found (EGL could not open a display)}"
if [[ -z $gl_line ]]; then
    exit 1
fi
if [[ $gl_line == *llvmpipe* || $gl_line == *softpipe* ]] && [[ ${ALLOW_SOFTWARE:-} != 1 ]]; then
    echo "gpu_check: EGL found a software renderer, not a GPU (set INSITU_EGL_DEVICE, or ALLOW_SOFTWARE=1)" >&2
    exit 1
fi

status=0
echo "== gpu_check: the whole suite"
junit=$build/gpu_check_junit.xml
ctest --test-dir "$build" --output-on-failure -j"$jobs" --output-junit "$junit" || status=1
bash tools/test_skips.sh "$junit" "$build/tests/left_out.txt"

echo "== gpu_check: paper-scene benchmark"
bench=$build/tests/insitu_bench
if [[ $quick == quick ]]; then
    "$bench" --scene paper --quick --frames 5 --csv "$build/gpu_paper.csv" || status=1
    "$bench" --scene farfield --quick --frames 5 --check --csv "$build/gpu_farfield.csv" || status=1
else
    "$bench" --scene paper --frames 7 --csv "$build/gpu_paper.csv" --ref "$build/gpu_ref_paper.bin" || status=1
    "$bench" --scene farfield --frames 7 --check --csv "$build/gpu_farfield.csv" --ref "$build/gpu_ref_paper.bin" ||
        status=1
fi
echo "== gpu_check: CSVs: $build/gpu_paper.csv, $build/gpu_farfield.csv"
column -s, -t <"$build/gpu_paper.csv" 2>/dev/null || cat "$build/gpu_paper.csv"
if ((status != 0)); then
    echo "== gpu_check: FAILED (see above)" >&2
    exit 1
fi
echo "== gpu_check: passed on ${gl_line#GL: }"
