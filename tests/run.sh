#!/usr/bin/env bash
# run.sh -- builds insitu and runs every test.
#
# Usage: tests/run.sh
#
# Installs the Debian packages that are missing (as root; otherwise it says which are
# missing and how to install them), configures build/ (reusing it when it is there), builds
# with two jobs and runs ctest, then lists what did not run: every test that skipped, with the
# reason it printed, and every group of tests left out at configure time, with the reason
# (tools/test_skips.sh). Exits with ctest's status; in CI (CI=true) a skip or a left-out group
# not named in tests/ci_skips_allowed.txt fails it too. The GL tests run headless through EGL
# on whatever driver there is: Mesa's llvmpipe on a machine without a GPU.
set -uo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root" || exit 1

bash tools/install_deps.sh || exit 1

cache=build/CMakeCache.txt
if [[ -f $cache ]]; then
    home=$(sed -n 's/^CMAKE_HOME_DIRECTORY:INTERNAL=//p' "$cache")
    if [[ -n $home && $home != "$root" ]]; then
        echo "run.sh: build/ was configured for $home, not $root;" \
             "remove build/ and run this again" >&2
        exit 1
    fi
    cmake -S . -B build || exit 1
else
    cmake -S . -B build -DCMAKE_BUILD_TYPE=RelWithDebInfo || exit 1
fi
cmake --build build -j2 || exit 1

echo
echo "== ctest ($(sed -n 's/^CMAKE_BUILD_TYPE:STRING=//p' "$cache") build in $root/build)"
junit=build/Testing/run_sh_junit.xml
rm -f "$junit"
junit_args=()
ctest_help=$(ctest --help 2>&1)
if [[ $ctest_help == *--output-junit* ]]; then   # CMake >= 3.21 (Debian 12: 3.25)
    junit_args=(--output-junit "$root/$junit")
fi
ctest --test-dir build --output-on-failure -j2 "${junit_args[@]}"
status=$?
echo "run.sh: ctest exited with status $status"

# What did not run, and why: tests that skipped (CTest counts them as passed) and groups left
# out at configure time (tests/left_out.txt, written by tests/CMakeLists.txt).
bash tools/test_skips.sh "$junit" build/tests/left_out.txt
skips=$?
if ((skips == 2)); then
    echo "run.sh: CI=true, and a test skipped or a group was left out that the CI machine can run:" \
         "that fails the run (tools/test_skips.sh; tests/ci_skips_allowed.txt lists the exceptions)" >&2
    ((status == 0)) && status=1
fi
exit "$status"
