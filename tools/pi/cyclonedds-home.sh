#!/usr/bin/env bash
# Lay out Debian's Cyclone DDS C library (cyclonedds-dev, cyclonedds-tools) as the single
# prefix the Python binding's source build wants in CYCLONEDDS_HOME:
#   include/dds/dds.h (+ features.h), include/{ddsc,idl,idlc}, lib/libddsc.so,
#   lib/libcycloneddsidl.so, bin/idlc
# Debian splits these over /usr/include, /usr/include/<triplet>/dds and /usr/lib/<triplet>,
# so the prefix is a tree of symlinks into them.
#
#   tools/pi/cyclonedds-home.sh PREFIX [ROOT]
#
# ROOT (default /) is where the packages are installed (a `dpkg -x` tree for testing).
set -euo pipefail
PREFIX="${1:?usage: cyclonedds-home.sh PREFIX [ROOT]}"
ROOT="${2:-/}"
ROOT="${ROOT%/}"
triplet="$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || gcc -dumpmachine)"
[ -f "$ROOT/usr/include/dds/dds.h" ] || { echo "cyclonedds-home.sh: no $ROOT/usr/include/dds/dds.h: install cyclonedds-dev" >&2; exit 1; }
[ -e "$ROOT/usr/lib/$triplet/libddsc.so" ] || { echo "cyclonedds-home.sh: no $ROOT/usr/lib/$triplet/libddsc.so" >&2; exit 1; }
rm -rf "$PREFIX"
mkdir -p "$PREFIX/include/dds" "$PREFIX/lib" "$PREFIX/bin"
for entry in "$ROOT/usr/include/dds/"* "$ROOT/usr/include/$triplet/dds/"*; do
    [ -e "$entry" ] && ln -sfn "$entry" "$PREFIX/include/dds/$(basename "$entry")"
done
for dir in ddsc idl idlc; do
    [ -e "$ROOT/usr/include/$dir" ] && ln -sfn "$ROOT/usr/include/$dir" "$PREFIX/include/$dir"
done
for lib in "$ROOT/usr/lib/$triplet"/libddsc.so* "$ROOT/usr/lib/$triplet"/libcycloneddsidl.so* "$ROOT/usr/lib/$triplet/cmake"; do
    [ -e "$lib" ] && ln -sfn "$lib" "$PREFIX/lib/$(basename "$lib")"
done
if [ -e "$ROOT/usr/bin/idlc" ]; then ln -sfn "$ROOT/usr/bin/idlc" "$PREFIX/bin/idlc"; fi
echo "CYCLONEDDS_HOME=$PREFIX"
