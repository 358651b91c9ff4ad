#!/usr/bin/env bash
# Build MPEG's pc_error (mpeg-pcc-dmetric) into a cache directory, for tools/check_metrics.py.
#
# pc_error's code is never part of pccodec: this script takes it from a source tree or git
# directory you give, or clones the public repository, and builds it outside the repo.
# `make test` does not need it.
#
# usage: tools/build_pc_error.sh [--source DIR|GITDIR] [--rev REV] [--cache DIR] [--quiet]
#   --source  a checkout of mpeg-pcc-dmetric, or a bare git directory (default: git clone of
#             https://github.com/MPEGGroup/mpeg-pcc-dmetric)
#   --rev     revision to build from a git source (default HEAD)
#   --cache   where to put the source and the build (default $PCCODEC_CACHE/pc_error, else
#             ~/.cache/pccodec/pc_error)
# Prints the path of the built binary on its last line.
set -euo pipefail

usage() { sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; }

SOURCE=""; REV="HEAD"; QUIET=0
CACHE="${PCCODEC_CACHE:-$HOME/.cache/pccodec}/pc_error"
REPO_URL="https://github.com/MPEGGroup/mpeg-pcc-dmetric"
while [ $# -gt 0 ]; do
  case "$1" in
    --source) SOURCE="$2"; shift 2;;
    --rev) REV="$2"; shift 2;;
    --cache) CACHE="$2"; shift 2;;
    --quiet) QUIET=1; shift;;
    -h|--help) usage; exit 0;;
    *) echo "build_pc_error.sh: unknown option $1 (see --help)" >&2; exit 2;;
  esac
done
for tool in cmake make c++; do
  command -v "$tool" >/dev/null || { echo "build_pc_error.sh: needs $tool" >&2; exit 1; }
done
log() { [ "$QUIET" = 1 ] || echo "build_pc_error.sh: $*" >&2; }
run() { if [ "$QUIET" = 1 ]; then "$@" >/dev/null; else "$@" >&2; fi; }

SRC="$CACHE/src"
mkdir -p "$CACHE"
rm -rf "$SRC"
if [ -z "$SOURCE" ]; then
  log "cloning $REPO_URL"
  run git clone --quiet "$REPO_URL" "$SRC"
  git -C "$SRC" checkout --quiet "$REV"
elif [ -f "$SOURCE/source/CMakeLists.txt" ]; then
  log "copying the source tree $SOURCE"
  mkdir -p "$SRC"; cp -r "$SOURCE/." "$SRC/"
elif git --git-dir="$SOURCE" rev-parse --verify --quiet "$REV^{commit}" >/dev/null; then
  log "extracting $REV from the git directory $SOURCE"
  mkdir -p "$SRC"; git --git-dir="$SOURCE" archive "$REV" | tar -x -C "$SRC"
else
  echo "build_pc_error.sh: $SOURCE is neither an mpeg-pcc-dmetric checkout nor a git dir" >&2
  exit 1
fi
[ -f "$SRC/source/CMakeLists.txt" ] || { echo "build_pc_error.sh: no source/CMakeLists.txt" >&2; exit 1; }

BUILD="$CACHE/build"
log "building in $BUILD"
run cmake -S "$SRC/source" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release
run cmake --build "$BUILD" --config Release --parallel "${JOBS:-2}"
BIN="$(find "$BUILD" -type f -name pc_error -perm -u+x | head -n 1)"
[ -n "$BIN" ] || { echo "build_pc_error.sh: build produced no pc_error binary" >&2; exit 1; }
"$BIN" --help >/dev/null 2>&1 || true
echo "$BIN"
