#!/usr/bin/env bash
# Packages the release `grasp` binary for shipping to cluster nodes: the binary without its debug
# info, and the debug info beside it as a separate file that debuggers and backtraces find
# through the binary's GNU debug link.
#
# Usage: deploy/package.sh [OUT_DIR]       (default: dist/)
#   Builds `cargo build --release --locked -p grasp-cli` unless target/release/grasp exists and is
#   newer than every source file (pass --build to force the build), then writes
#     OUT_DIR/grasp             the stripped binary (what a node runs)
#     OUT_DIR/grasp.debug       its debug info (line tables of every crate; keep it with the run)
#     OUT_DIR/grasp-<version>-<target>.tar.gz   both, for one copy per node
#   and prints the sizes, the last line as `binary: <MiB> MiB`.
#
# Why split and not build without debug info: `[profile.release]` keeps line tables so that a
# panic's backtrace names our frames by file and line; stripping after the build keeps that for
# whoever holds grasp.debug, costs no rebuild, and ships a binary a fraction of the size.
# Needs binutils (objcopy). Run from anywhere inside the repository.
set -euo pipefail
cd "$(dirname "$0")/.."
build=0
if [[ "${1:-}" == "--build" ]]; then
  build=1
  shift
fi
out=${1:-dist}
bin=target/release/grasp
if [[ $build == 1 || ! -x $bin ]] || [[ -n "$(find pipeline Cargo.toml Cargo.lock -newer "$bin" -name '*.rs' -o -newer "$bin" -name 'Cargo.*' | head -1)" ]]; then
  cargo build --release --locked -p grasp-cli
fi
command -v objcopy >/dev/null || { echo "deploy/package.sh: needs objcopy (apt-get install binutils)" >&2; exit 2; }
mkdir -p "$out"
cp "$bin" "$out/grasp.full"
objcopy --only-keep-debug "$out/grasp.full" "$out/grasp.debug"
objcopy --strip-debug --strip-unneeded --add-gnu-debuglink="$out/grasp.debug" "$out/grasp.full" "$out/grasp"
rm "$out/grasp.full"
"$out/grasp" --version >/dev/null
version=$("$out/grasp" --version | awk '{print $2}')
target=$(rustc -vV | awk '/^host:/ {print $2}')
tarball="grasp-$version-$target.tar.gz"
tar -C "$out" -czf "$out/$tarball" grasp grasp.debug
mib() { awk -v b="$(stat -c %s "$1")" 'BEGIN { printf "%.1f", b / 1048576 }'; }
echo "unstripped: $(mib "$bin") MiB ($bin)"
echo "debug info: $(mib "$out/grasp.debug") MiB ($out/grasp.debug)"
echo "tarball: $(mib "$out/$tarball") MiB ($out/$tarball)"
echo "binary: $(mib "$out/grasp") MiB"
