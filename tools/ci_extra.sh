#!/usr/bin/env bash
# ci_extra.sh -- the checks too slow for every push (issue 8, "never hurt the host"):
#   (a) the whole test suite built with AddressSanitizer + UndefinedBehaviorSanitizer
#       (-DINSITU_SANITIZE=ON, gcc) in its own build folder; any sanitizer report fails a test;
#   (b) the libFuzzer targets (tests/fuzz, clang, -DINSITU_FUZZ=ON), each run for
#       FUZZ_SECONDS (default 60) from its seed corpus; any crash, leak, sanitizer report or
#       timeout fails;
#   (c) the mutation check (tools/mutation_check.sh, its list tools/mutations.txt): each
#       deliberate breakage of the library or the shaders, one at a time, must make the tests
#       named for it fail; one that survives fails (a few minutes on 2 cores).
# Usage: tools/ci_extra.sh [sanitize|fuzz|mutation|all]     (default all)
# Environment: BUILD_ROOT (default build-ci-extra, under the repository), JOBS (default 2),
#              FUZZ_SECONDS (default 60).
# Takes about 15-20 minutes on 2 cores (the sanitizer build and suite dominate).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
root=$(pwd)
what=${1:-all}
build_root=${BUILD_ROOT:-$root/build-ci-extra}
jobs=${JOBS:-2}
fuzz_seconds=${FUZZ_SECONDS:-60}
# the targets and their seed corpora (tests/fuzz/corpus/NAME): the params parser, the
# ParaView colormap reader, the replay tool's snapshot readers
FUZZ_TARGETS=(params colormap snapshot)

bash tools/install_deps.sh

sanitize() {
    local b=$build_root/sanitize
    echo "== ci_extra: ASan + UBSan build and full test suite in $b"
    cmake -S "$root" -B "$b" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DINSITU_SANITIZE=ON || return 1
    cmake --build "$b" -j"$jobs" || return 1
    # --repeat until-pass:2: LeakSanitizer's exit-time scan now and then dies itself
    # ("Tracer caught signal 11", while llvmpipe's threads wind down); a real finding fails
    # both tries
    ctest --test-dir "$b" -j"$jobs" --output-on-failure --repeat until-pass:2
}

fuzz() {
    local b=$build_root/fuzz
    echo "== ci_extra: libFuzzer targets (clang) in $b"
    CC=clang CXX=clang++ cmake -S "$root" -B "$b" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DINSITU_FUZZ=ON \
        -DINSITU_BUILD_EXAMPLES=OFF || return 1
    local targets=()
    for t in "${FUZZ_TARGETS[@]}"; do targets+=("fuzz_$t"); done
    cmake --build "$b" -j"$jobs" --target "${targets[@]}" || return 1
    local failed=0
    for t in "${FUZZ_TARGETS[@]}"; do
        local work=$b/run_$t
        rm -rf "$work"
        mkdir -p "$work/corpus" "$work/artifacts"
        echo "== fuzz_$t: ${fuzz_seconds} s"
        # new inputs go to the scratch corpus (first folder); the seeds are only read
        if ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
            "$b/tests/fuzz/fuzz_$t" -max_total_time="$fuzz_seconds" -timeout=10 -rss_limit_mb=2048 \
                -print_final_stats=1 -artifact_prefix="$work/artifacts/" \
                "$work/corpus" "$root/tests/fuzz/corpus/$t" >"$work/log.txt" 2>&1; then
            echo "fuzz_$t: $(grep -E '^Done [0-9]+ runs' "$work/log.txt" || echo 'no summary')"
        else
            echo "fuzz_$t FAILED; the end of its log ($work/log.txt):" >&2
            tail -n 60 "$work/log.txt" >&2
            ls -l "$work/artifacts" >&2 || true
            failed=1
        fi
    done
    return $failed
}

mutation() {
    echo "== ci_extra: mutation check in $build_root/mutation"
    BUILD=$build_root/mutation JOBS=$jobs bash tools/mutation_check.sh
}

# (set -e does not reach into a function called as part of && or ||: each status is
# checked here)
status=0
case $what in
    sanitize) sanitize || status=1 ;;
    fuzz) fuzz || status=1 ;;
    mutation) mutation || status=1 ;;
    all) sanitize || status=1; fuzz || status=1; mutation || status=1 ;;
    *) echo "usage: $0 [sanitize|fuzz|mutation|all]" >&2; exit 2 ;;
esac
if ((status != 0)); then
    echo "== ci_extra: $what FAILED" >&2
    exit 1
fi
echo "== ci_extra: $what passed"
