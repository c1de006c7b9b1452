#!/usr/bin/env bash
# install_deps.sh -- makes sure the Debian packages insitu needs are installed.
#
# Usage: tools/install_deps.sh [EXTRA_PACKAGE...]
#
# Checks each package with dpkg-query. When some are missing: as root, runs apt-get update
# once and installs only the missing ones; as another user, names them, says how to install
# them and exits 1. Used by examples/demo.sh and tests/run.sh, so this is the one place the
# package list lives (README.md, "Dependencies", says what each is for).
set -euo pipefail

packages=(
    build-essential   # C compiler, make
    cmake             # build
    pkg-config        # finds inih; the pkg-config file for consumers
    libegl-dev        # EGL headers and libEGL (libglvnd)
    libgl-dev         # OpenGL headers and libOpenGL (libglvnd)
    libegl-mesa0      # Mesa's EGL: headless (device / surfaceless) displays
    libgl1-mesa-dri   # Mesa's drivers, llvmpipe among them (rendering without a GPU)
    libopenexr-dev    # OpenEXRCore: writing the frames
    libinih-dev       # inih: params files
    libcjson-dev      # cJSON: ParaView colormap presets
    libhdf5-dev       # HDF5: examples that read simulation snapshots; the tradeoff bench
    openexr           # exrheader: looking at frames
    libvtk9-dev       # VTK: the VTK adapter and the replay tool's .vti/.vtp/.vtk input
    gfortran          # Fortran: the `use insitu` module and the Fortran example
    liblammps-dev     # LAMMPS's C library: the LAMMPS example (a granular pour)
    gnuplot-nox       # insitu_bench's pictures: farfield side by side, the tradeoff plot
    clang             # libFuzzer targets in tests/fuzz (tools/ci_extra.sh)
    valgrind          # CTest valgrind.render (memcheck of a full render)
)
packages+=("$@")

if ! command -v dpkg-query >/dev/null 2>&1; then
    echo "install_deps: no dpkg-query here (not Debian?); make sure these or their" \
         "equivalents are installed: ${packages[*]}" >&2
    exit 0
fi

missing=()
for p in "${packages[@]}"; do
    status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
    if [[ $status != "install ok installed" ]]; then
        missing+=("$p")
    fi
done

if ((${#missing[@]} == 0)); then
    echo "install_deps: all ${#packages[@]} Debian packages are installed"
    exit 0
fi

if [[ $(id -u) -ne 0 ]]; then
    echo "install_deps: missing Debian packages: ${missing[*]}" >&2
    echo "install them as root, then run this again:" >&2
    echo "    sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
    exit 1
fi

echo "install_deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update
apt-get install -y --no-install-recommends "${missing[@]}" </dev/null
