#!/usr/bin/env bash
# test_skips.sh -- what a ctest run did not run, and why.
#
# Usage: tools/test_skips.sh JUNIT.xml [LEFT_OUT.txt]
#   JUNIT.xml     ctest --output-junit's file
#   LEFT_OUT.txt  the groups left out at configure time, "GROUP: REASON" a line
#                 (tests/CMakeLists.txt writes build/tests/left_out.txt)
# Prints each skipped test with the line it gave as its reason (the first line of its output
# holding "SKIP"/"skip", else the skip rule CTest matched), then each left-out group.
# Exit status: 0; 2 when CI=true and any of them is not excused by a line of
# tests/ci_skips_allowed.txt (an extended regex matched against "NAME: REASON"; # comments).
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
junit=${1:?usage: test_skips.sh JUNIT.xml [LEFT_OUT.txt]}
left_out=${2:-}
allowed=$root/tests/ci_skips_allowed.txt

lines=()
if [[ -f $junit ]]; then
    # one "NAME: REASON" line per skipped test case
    while IFS= read -r l; do lines+=("test $l"); done < <(awk '
        function unesc(s) { gsub(/&lt;/, "<", s); gsub(/&gt;/, ">", s); gsub(/&quot;/, "\"", s);
                            gsub(/&apos;/, "\047", s); gsub(/&amp;/, "\\&", s); return s }
        /<testcase / { name = $0; sub(/.*<testcase name="/, "", name); sub(/".*/, "", name);
                       skipped = 0; rule = ""; why = ""; inout = 0 }
        /<skipped / { skipped = 1; rule = $0; sub(/.*message="/, "", rule); sub(/".*/, "", rule) }
        /<system-out>/ { inout = 1; sub(/.*<system-out>/, "") }
        inout && why == "" && /[Ss][Kk][Ii][Pp]/ { why = $0; sub(/<\/system-out>.*/, "", why) }
        /<\/system-out>/ { inout = 0 }
        /<\/testcase>/ { if (skipped) print name ": " (why != "" ? unesc(why) : "(" rule ")") }
    ' "$junit")
else
    echo "test_skips.sh: no $junit: cannot say which tests skipped" >&2
    lines+=("check no JUnit file from ctest: the skipped tests cannot be listed")
fi
if [[ -n $left_out && -f $left_out ]]; then
    while IFS= read -r l; do [[ -n $l ]] && lines+=("group $l"); done <"$left_out"
elif [[ -n $left_out ]]; then
    echo "test_skips.sh: no $left_out: cannot say which groups were left out" >&2
fi

echo
if ((${#lines[@]} == 0)); then
    echo "== not run: nothing (no test skipped, no group left out)"
    exit 0
fi
echo "== not run (${#lines[@]}): skipped tests and groups left out at configure time, and why"
unexcused=0
for l in "${lines[@]}"; do
    mark=""
    if [[ ${CI:-} == true ]]; then
        excused=0
        if [[ -f $allowed ]]; then
            while IFS= read -r re; do
                [[ -z $re || $re == \#* ]] && continue
                if [[ ${l#* } =~ $re ]]; then excused=1; break; fi
            done <"$allowed"
        fi
        if ((excused)); then mark=" (allowed in CI: tests/ci_skips_allowed.txt)"; else mark=" (NOT allowed in CI)"; unexcused=$((unexcused + 1)); fi
    fi
    ((${#l} > 200)) && l="${l:0:197}..."
    echo "  $l$mark"
done
if [[ ${CI:-} == true ]] && ((unexcused > 0)); then
    exit 2
fi
exit 0
