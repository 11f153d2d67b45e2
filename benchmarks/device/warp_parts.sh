#!/usr/bin/env bash
# Here, before device calls that need MuJoCo Warp: warp-lang's wheel (149 MB) is larger than
# what one call carries (64 MiB with the tree), so it travels in parts over several calls of
# one lease. This strips the CPU-only compiler (warp/bin/warp-clang.so) and the examples and
# tests, packs the rest with zstd, and splits it into 22 MB parts in .wp-stage/ (ignored).
# Carry one part a call in .wp/ (ignored) and have each call `cp .wp/* /tmp/wp/` there; the
# last call also carries the zstandard wheel (the image has no zstd) and runs
# benchmarks/device/warp_install.sh, which puts warp into /tmp/site.
#   bash benchmarks/device/warp_parts.sh        (about 10 minutes on 2 loaded cores)
set -eu
version=${WARP_VERSION:-1.19.0}
stage=.wp-stage
work=$(mktemp -d)
plat="--platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64"
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
  --implementation cp $plat -d "$work" "warp-lang==$version" zstandard
mkdir -p "$work/tree" "$stage"
unzip -q "$work"/warp_lang-*.whl -d "$work/tree"
rm -rf "$work/tree/warp/bin/warp-clang.so" "$work/tree/warp/examples" "$work/tree/warp/tests"
tar cf - -C "$work/tree" . | zstd -q -19 -T0 -o "$work/warp.tar.zst"
rm -f "$stage"/part*
split -b 22m -d "$work/warp.tar.zst" "$stage/part"
cp "$work"/zstandard-*.whl "$stage/"
rm -rf "$work"
ls -la "$stage"
