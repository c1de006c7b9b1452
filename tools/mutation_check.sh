#!/usr/bin/env bash
# mutation_check.sh -- proves the tests bite: applies each deliberate breakage of
# tools/mutations.txt to the library or the shaders, one at a time, rebuilds, runs the tests
# that should catch it, and fails if any breakage survives (its tests all pass).
#
# Usage: tools/mutation_check.sh [LIST] [NAME...]
#   LIST   the mutation list (default tools/mutations.txt; its head says the format)
#   NAME   only these entries (default: all)
# Environment: BUILD (default build-mutation, under the repository: a build folder of its own,
#              configured and built once, then rebuilt incrementally for each mutation),
#              JOBS (default 2), TEST_TIMEOUT (seconds a test, default 240).
#
# Each entry's snippet is searched for in insitu/src and shaders/ (*.c, *.h, *.glsl) when the
# check runs, so files may move: a snippet found zero times or more than once fails the check
# before anything is changed (the list must be fixed). The file is restored after each
# mutation, and on any exit (a trap), and compared with its original. Before the mutations the
# tests of every entry run on the unbroken build and must pass; a mutation that does not
# compile is an error of the list, not a kill. Prints one line per mutation and the kill rate.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
root=$(pwd)
list=${1:-tools/mutations.txt}
[[ $# -gt 0 ]] && shift
only=("$@")
build=${BUILD:-$root/build-mutation}
jobs=${JOBS:-2}
timeout=${TEST_TIMEOUT:-240}
roots=(insitu/src shaders)

die() { echo "mutation_check: $*" >&2; exit 2; }
[[ -f $list ]] || die "no list $list"

# ---------------------------------------------------------------- the list
names=(); whats=(); finds=(); repls=(); targets=(); tests=()
flush() {
    if [[ -n ${e_name:-} ]]; then
        [[ -n ${e_find:-} && -n ${e_repl+x} && -n ${e_tests:-} ]] || die "entry '$e_name': find, replace and tests are required"
        names+=("$e_name"); whats+=("${e_what:-}"); finds+=("$e_find"); repls+=("$e_repl")
        targets+=("${e_targets:-all}"); tests+=("$e_tests")
    fi
    e_name=""; e_what=""; e_find=""; unset e_repl; e_targets=""; e_tests=""
}
e_name=""
while IFS= read -r line || [[ -n $line ]]; do
    [[ $line == \#* ]] && continue
    if [[ -z ${line//[[:space:]]/} ]]; then flush; continue; fi
    key=${line%%:*}; val=${line#*: }
    case $key in
        name) e_name=$val ;;
        what) e_what=$val ;;
        find) e_find=$val ;;
        replace) e_repl=$val ;;
        targets) e_targets=$val ;;
        tests) e_tests=$val ;;
        *) die "$list: unknown key '$key' in '$line'" ;;
    esac
done <"$list"
flush
((${#names[@]} > 0)) || die "no entries in $list"

selected=()
for i in "${!names[@]}"; do
    if ((${#only[@]} == 0)); then selected+=("$i"); continue; fi
    for n in "${only[@]}"; do [[ ${names[$i]} == "$n" ]] && selected+=("$i"); done
done
((${#selected[@]} > 0)) || die "none of '${only[*]}' is in $list"

# ---------------------------------------------------------------- where each snippet is
# count_in FILE SNIPPET: occurrences of SNIPPET (literal) in FILE
count_in() { perl -0777 -ne 'BEGIN { $f = shift @ARGV } $c += () = /\Q$f\E/g; END { print $c + 0 }' "$2" "$1"; }
files=()
bad=0
for i in "${selected[@]}"; do
    total=0; where=""
    while IFS= read -r f; do
        c=$(count_in "$f" "${finds[$i]}")
        if ((c > 0)); then total=$((total + c)); where="$f"; fi
    done < <(grep -rlF --include='*.c' --include='*.h' --include='*.glsl' -- "${finds[$i]}" "${roots[@]}")
    if ((total != 1)); then
        echo "mutation_check: ${names[$i]}: the snippet occurs $total times in ${roots[*]} (must be once): '${finds[$i]}'" >&2
        bad=1
    fi
    files[$i]=$where
done
((bad == 0)) || die "fix tools/mutations.txt: every snippet must occur exactly once"

# ---------------------------------------------------------------- restore on any exit
backup=$(mktemp -d)
current=""
# (written anew, not copied with its old time stamp: the build must see the file change again,
# or it would keep the mutated object)
restore() {
    if [[ -n $current ]]; then
        cat "$backup/orig" >"$current"
        current=""
    fi
}
trap 'restore; rm -rf "$backup"' EXIT
trap 'exit 130' INT TERM

# ---------------------------------------------------------------- build once, baseline
all_targets=()
for i in "${selected[@]}"; do for t in ${targets[$i]}; do all_targets+=("$t"); done; done
mapfile -t all_targets < <(printf '%s\n' "${all_targets[@]}" | sort -u)
echo "== mutation_check: ${#selected[@]} mutations; build folder $build"
if [[ ! -f $build/CMakeCache.txt ]]; then
    cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo >"$build.configure.log" 2>&1 ||
        { cat "$build.configure.log" >&2; die "configure failed"; }
fi
t0=$SECONDS
cmake --build "$build" -j"$jobs" --target "${all_targets[@]}" >"$backup/build.log" 2>&1 ||
    { tail -40 "$backup/build.log" >&2; die "the unbroken build failed"; }
# (one ctest run per distinct regex: CMake's regex engine refuses one alternation of them all)
declare -A seen=()
nbase=0
for i in "${selected[@]}"; do
    re=${tests[$i]}
    [[ -n ${seen[$re]:-} ]] && continue
    seen[$re]=1
    if ! ctest --test-dir "$build" -R "$re" -j"$jobs" --timeout "$timeout" >"$backup/base.log" 2>&1; then
        tail -30 "$backup/base.log" >&2
        die "${names[$i]}: its tests fail on the unbroken code: nothing could be told from the mutation"
    fi
    c=$(grep -cE '^ *[0-9]+/[0-9]+ Test' "$backup/base.log")
    ((c > 0)) || die "${names[$i]}: the regex '$re' selects no test"
    nbase=$((nbase + c))
done
echo "baseline: $nbase tests pass on the unbroken code ($((SECONDS - t0)) s with the build)"

# ---------------------------------------------------------------- one mutation at a time
killed=0; survived=(); n=0
for i in "${selected[@]}"; do
    n=$((n + 1))
    f=${files[$i]}
    cp -p "$f" "$backup/orig"
    current=$f
    perl -0777 -pi -e 'BEGIN { $f = shift @ARGV; $r = shift @ARGV } s/\Q$f\E/$r/' "${finds[$i]}" "${repls[$i]}" "$f"
    if cmp -s "$f" "$backup/orig"; then
        restore
        die "${names[$i]}: the replacement changed nothing in $f"
    fi
    t1=$SECONDS
    # shellcheck disable=SC2086
    if ! cmake --build "$build" -j"$jobs" --target ${targets[$i]} >"$backup/build.log" 2>&1; then
        tail -20 "$backup/build.log" >&2
        restore
        die "${names[$i]}: the mutated code does not build (a mutation must compile to prove anything)"
    fi
    ctest --test-dir "$build" -R "${tests[$i]}" -j"$jobs" --timeout "$timeout" >"$backup/run.log" 2>&1
    rc=$?
    ran=$(grep -cE '^ *[0-9]+/[0-9]+ Test' "$backup/run.log")
    failed=$(grep -E '^ *[0-9]+/[0-9]+ Test' "$backup/run.log" | grep -vc ' Passed ')
    restore
    cmp -s "$f" "$backup/orig" || die "${names[$i]}: $f was not restored"
    if ((ran == 0)); then
        die "${names[$i]}: the regex '${tests[$i]}' selects no test"
    fi
    if ((rc != 0 && failed > 0)); then
        killed=$((killed + 1))
        printf '[%2d/%d] killed    %-26s %d of %d tests failed (%d s)  %s\n' "$n" "${#selected[@]}" "${names[$i]}" \
            "$failed" "$ran" $((SECONDS - t1)) "$f"
    else
        survived+=("${names[$i]}")
        printf '[%2d/%d] SURVIVED  %-26s %d tests passed (%d s)  %s: %s\n' "$n" "${#selected[@]}" "${names[$i]}" \
            "$ran" $((SECONDS - t1)) "$f" "${whats[$i]}"
    fi
done
# the last build is of mutated code: bring the build back to the sources
cmake --build "$build" -j"$jobs" --target "${all_targets[@]}" >/dev/null 2>&1 || true

total=${#selected[@]}
echo "== mutation_check: killed $killed of $total mutations ($((100 * killed / total))%) in $((SECONDS - t0)) s"
if ((${#survived[@]} > 0)); then
    echo "mutation_check: survived (the tests named for them did not fail): ${survived[*]}" >&2
    exit 1
fi
exit 0
