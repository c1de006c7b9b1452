#!/usr/bin/env bash
# run.sh -- builds insitu and runs every test.
#
# Usage: tests/run.sh
#
# Installs the Debian packages that are missing (as root; otherwise it says which are
# missing and how to install them), configures build/ (reusing it when it is there), builds
# with two jobs and runs ctest. Exits with ctest's status. The GL tests run headless through
# EGL on whatever driver there is: Mesa's llvmpipe on a machine without a GPU.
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
ctest --test-dir build --output-on-failure -j2
status=$?
echo "run.sh: ctest exited with status $status"
exit "$status"
