#!/usr/bin/env bash
# demo.sh -- from a fresh Debian 12 machine to pictures of a running simulation.
#
# Usage: examples/demo.sh [STEPS]        (default 100 steps: 40 frames from two cameras)
#
# Installs the Debian packages that are missing (as root; otherwise it says which are
# missing and how to install them), builds insitu and the blast example into build/, runs
# the example with examples/blast/blast.ini and says where the frames are and how to look
# at them.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
steps=${1:-100}

bash tools/install_deps.sh

if [[ ! -f build/CMakeCache.txt ]]; then
    cmake -S . -B build -DCMAKE_BUILD_TYPE=RelWithDebInfo
else
    cmake -S . -B build
fi
cmake --build build -j2 --target insitu_example_blast

# The params file's output directory is relative to the params file, so running a copy in
# build/demo/ puts the frames there and keeps the source tree clean.
demo=$root/build/demo
mkdir -p "$demo"
cp examples/blast/blast.ini "$demo/blast.ini"
rm -f "$demo"/frames/*.exr
echo
echo "== running the blast example for $steps steps (params: examples/blast/blast.ini)"
build/examples/insitu_example_blast "$demo/blast.ini" "$steps"

shopt -s nullglob
frames=("$demo"/frames/*.exr)
echo
if ((${#frames[@]} == 0)); then
    echo "No frames were written: see the warnings above." >&2
    exit 1
fi
first=${frames[0]}
last=${frames[${#frames[@]} - 1]}
echo "== ${#frames[@]} frames in $demo/frames/"
echo
echo "Header of $first:"
# The params text that made the frame is in the header too; shown here as one line.
exrheader "$first" | awk '
    in_params { if ($0 ~ /"$/) in_params = 0; next }
    /^insitu\.params / { print "insitu.params (type string): the params file text";
                          if ($0 !~ /"$/ || $0 ~ /: "$/) in_params = 1; next }
    { print }'
echo

# PNG previews of the last step of each camera, if a converter is installed.
pngs=()
for cam in main top; do
    cam_frames=("$demo"/frames/blast_"$cam"_*.exr)
    ((${#cam_frames[@]} > 0)) || continue
    src=${cam_frames[${#cam_frames[@]} - 1]}
    png="$demo/$(basename "${src%.exr}").png"
    if command -v oiiotool >/dev/null 2>&1 &&
        oiiotool "$src" --ch R,G,B --colorconvert linear sRGB -d uint8 -o "$png" 2>/dev/null; then
        pngs+=("$png")
    elif command -v convert >/dev/null 2>&1 &&
        convert "$src" -alpha off -colorspace sRGB "$png" 2>/dev/null; then
        pngs+=("$png")
    fi
done
if ((${#pngs[@]} > 0)); then
    echo "PNG previews of the last step: ${pngs[*]}"
    echo
fi

cat <<HOWTO
To look at the frames:
  exrheader $last                        # channels, attributes, the params text
  oiiotool $last --ch R,G,B --colorconvert linear sRGB -d uint8 -o last.png
  convert $last -alpha off -colorspace sRGB last.png       # ImageMagick
  # or open them in any EXR viewer (djv, tev, Blender, Nuke, Krita)
The frames hold premultiplied linear RGBA (the PNGs show it over black), a depth channel Z,
and the layers grid.* and points.* (each component's share of the colour). Edit
examples/blast/blast.ini (cameras, colormaps, opacity, every) and run this script again.
HOWTO
