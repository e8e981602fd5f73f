#!/usr/bin/env bash
# Packs what studies/gpu_warp.sh needs on the device machine into the ignored .whl/a and
# .whl/b (run here, with the package index reachable; the device machine reaches nothing):
#   bash studies/gpu_warp_pack.sh            # WARP_VERSION=1.20.1 by default
# .whl/a: the first 60 MiB of warp-lang's warp.so, xz-compressed (call 1 of gpu_warp.sh)
# .whl/b: the rest of it and its sha256, warp-clang.so.xz, the other files of warp-lang
#         (warp_rest.tar.xz) and the cp312 wheels of mujoco, mujoco-mjx and what they need
#         that the device image lacks (call 2). Each part stays under one call's 64 MiB
#         (mujoco 4.2.0, warp-lang 1.20.1: a 60 MiB, b 59 MiB).
# .whl/c: the same mujoco wheels with the pure-Python packages the image lacks (cma,
#         tomlkit, trimesh, h5netcdf): all the JAX-physics stages need (NO_WARP=1).
# The mujoco version is this checkout's (the device then steps the same MuJoCo).
set -euo pipefail
cd "$(dirname "$0")/.."
MJ=$(python3 -c "import mujoco; print(mujoco.__version__)")
WARP=${WARP_VERSION:-1.20.1}
rm -rf .whl && mkdir -p .whl/dl .whl/a .whl/b .whl/c .whl/unz
plat=(--platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64
      --platform manylinux2014_x86_64 --platform any)
python3 -m pip download -q --no-deps --python-version 3.12 --only-binary=:all: "${plat[@]}" \
  -d .whl/dl "mujoco==$MJ" "mujoco-core==$MJ" "mujoco-mjx==$MJ" trimesh h5netcdf \
  "warp-lang==$WARP"
# (no mujoco-studio, glfw, pyopengl: these stages do not render, and call 2 must stay
# under 64 MiB with the working tree: .whl/b is 59 MiB without them)
python3 -m pip download -q --no-deps --python-version 3.12 --only-binary=:all: "${plat[@]}" \
  -d .whl/c "cma==$(python3 -c "import cma; print(cma.__version__.split()[0])")" tomlkit
cp .whl/dl/mujoco*.whl .whl/dl/trimesh*.whl .whl/dl/h5netcdf*.whl .whl/c/
mv .whl/dl/mujoco*.whl .whl/dl/trimesh*.whl .whl/dl/h5netcdf*.whl .whl/b/
python3 -m zipfile -e .whl/dl/warp_lang-*.whl .whl/unz
bin=.whl/unz/warp/bin
xz -T0 -6 -c "$bin/warp.so" > .whl/warp.so.xz
sha256sum .whl/warp.so.xz | cut -d' ' -f1 > .whl/b/warp.so.xz.sha256
split -b 60M -a 2 .whl/warp.so.xz .whl/warp.so.xz.
mv .whl/warp.so.xz.aa .whl/a/
mv .whl/warp.so.xz.ab .whl/b/
[ ! -e .whl/warp.so.xz.ac ] || { echo "warp.so.xz does not fit two parts" >&2; exit 1; }
xz -T0 -6 -c "$bin/warp-clang.so" > .whl/b/warp-clang.so.xz
rm "$bin/warp.so" "$bin/warp-clang.so"
tar -C .whl/unz -cJf .whl/b/warp_rest.tar.xz .
rm -rf .whl/dl .whl/unz .whl/warp.so.xz
du -sh .whl/a .whl/b .whl/c
