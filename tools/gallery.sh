#!/usr/bin/env bash
# gallery.sh -- regenerates the pictures in docs/gallery/ that the README shows at its top.
#
# Usage: tools/gallery.sh            build what is needed into build/, render, write the PNGs
#        tools/gallery.sh --list     print the PNGs it writes (docs/gallery/NAME.png), one a line
#
# Every picture is made here from this checkout, so the gallery shows what the code does now:
#   blast_main, blast_top   the demo (examples/blast, blast.ini at 480x300 and 400x300, step 60)
#   replay_*                insitu_replay on the shared data sets (examples/replay/params/*.ini,
#                           the command lines of the replay.* tests, rendered at 3x their size)
#   farfield                insitu_bench --scene farfield --quick --plot: all splats ... raycast
# The tradeoff plot (docs/tradeoff.png) takes an hour and is made by its own command (README,
# "Speed against accuracy"); the gallery links to it as it is.
#
# It needs oiiotool (Debian openimageio-tools) for EXR -> PNG and gnuplot for the far-field
# strip; missing packages are installed through tools/install_deps.sh (as root), otherwise it
# names them and stops without touching docs/. A data set missing from ../shared/data (or
# $INSITU_DATA_DIR) leaves its old picture in place, and the script says so.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=$root/docs/gallery
data=${INSITU_DATA_DIR:-$root/../shared/data}

# name | params file | inputs (relative to the data folder, ':'-separated) | extra replay arguments
replays=(
    "replay_enzo|enzo.ini|enzo_moving7/moving7_0010|"
    "replay_gadget4|gadget4.ini|gadget4_lcdm_gas/snapshot_002.hdf5|"
    "replay_halo|halo.ini|vtk/halo_low_res.npy|"
    "replay_hydrogen|hydrogen.ini|vtk/hydrogen.vti|"
)
pictures=(blast_main blast_top farfield)
for r in "${replays[@]}"; do
    pictures+=("${r%%|*}")
done

if [[ ${1:-} == --list ]]; then
    for p in "${pictures[@]}"; do
        echo "docs/gallery/$p.png"
    done
    exit 0
fi
if (($# > 0)); then
    echo "usage: tools/gallery.sh [--list]" >&2
    exit 2
fi

cd "$root"
if ! bash tools/install_deps.sh openimageio-tools; then
    echo "gallery: not regenerated: install the packages named above first" >&2
    exit 1
fi

if [[ ! -f build/CMakeCache.txt ]]; then
    cmake -S . -B build -DCMAKE_BUILD_TYPE=RelWithDebInfo
else
    cmake -S . -B build
fi
cmake --build build -j2 --target insitu_example_blast insitu_replay insitu_bench

work=$root/build/gallery
rm -rf "$work"
mkdir -p "$work" "$out"

# EXR -> PNG as the README's "Looking at frames" says (premultiplied colour over black).
to_png() {
    oiiotool "$1" --ch R,G,B --colorconvert linear sRGB -d uint8 -o "$2"
}

# ---- the demo
mkdir -p "$work/blast"
sed -e 's/^width = 640/width = 480/' -e 's/^height = 400/height = 300/' examples/blast/blast.ini \
    >"$work/blast/blast.ini"
echo "== blast example, 60 steps"
build/examples/insitu_example_blast "$work/blast/blast.ini" 60
to_png "$work/blast/frames/blast_main_000060.exr" "$out/blast_main.png"
to_png "$work/blast/frames/blast_top_000060.exr" "$out/blast_top.png"

# ---- the shared data sets, replayed
kept=()
for r in "${replays[@]}"; do
    IFS='|' read -r name params inputs args <<<"$r"
    files=()
    missing=""
    IFS=':' read -r -a rel <<<"$inputs"
    for f in "${rel[@]}"; do
        [[ -e $data/$f ]] || missing=$data/$f
        files+=("$data/$f")
    done
    if [[ -n $missing ]]; then
        echo "gallery: $name: no $missing (../shared/data/README.md says where it comes from):" \
             "docs/gallery/$name.png is left as it was" >&2
        kept+=("$name")
        continue
    fi
    d=$work/$name
    mkdir -p "$d"
    # three times the tests' frame size, so the pictures are 384 pixels across
    awk '/^width = / { $3 *= 3 } /^height = / { $3 *= 3 } { print }' \
        "examples/replay/params/$params" >"$d/$params"
    echo "== $name: insitu_replay $params ${rel[*]} $args"
    # shellcheck disable=SC2086
    build/examples/replay/insitu_replay $args "$d/$params" "${files[@]}"
    shopt -s nullglob
    frames=("$d"/frames/*.exr)
    shopt -u nullglob
    if ((${#frames[@]} != 1)); then
        echo "gallery: $name: want one frame, got ${#frames[@]}" >&2
        exit 1
    fi
    to_png "${frames[0]}" "$out/$name.png"
done

# ---- the far-field comparison
echo "== insitu_bench --scene farfield --quick"
build/tests/insitu_bench --scene farfield --quick --frames 1 --csv "$work/farfield.csv" \
    --plot "$work/farfield.png"
cp "$work/farfield.png" "$out/farfield.png"   # the plot's .gp and .rgb stay in $work

echo
echo "gallery: wrote into docs/gallery/:"
ls -l "$out"
total=$(du -cb "$out"/*.png | tail -1 | cut -f1)
echo "gallery: $total bytes in all"
if ((${#kept[@]} > 0)); then
    echo "gallery: left as they were (data missing): ${kept[*]}"
fi
