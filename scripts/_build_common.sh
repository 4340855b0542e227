# shellcheck shell=bash
# What scripts/build_msgs.sh and scripts/build_package.sh share; sourced by both (after
# `set -euo pipefail`), not run on its own:
#   build_start NAME "$@"            ROOT (the repository, made the working directory), force
#                                    (1 with --force, usage error otherwise), VENV and PY (the
#                                    project's .venv and its python); then waits for the lock
#                                    build/.NAME.lock, so that concurrent runs build once
#   build_current STAMP WANT FILE... true unless --force, when STAMP holds WANT and every FILE
#                                    (the ament index markers of the build) exists
#   build_colcon STAMP WANT WHAT ARG...
#                                    `colcon build ARG...` into build/ and install/ (logs in log/)
#                                    with the venv as the only underlay, then WANT into STAMP;
#                                    WHAT names the result in the closing line
# NAME (build_msgs, build_package) prefixes every message.

build_start() {
  BUILD_NAME=$1
  shift
  ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
  cd "$ROOT"
  force=0
  case "${1:-}" in
    --force) force=1 ;;
    "") ;;
    *) echo "usage: $0 [--force]" >&2; exit 2 ;;
  esac
  VENV=$ROOT/.venv
  if [ ! -x "$VENV/bin/python" ]; then
    echo "[$BUILD_NAME] no virtual environment at $VENV: run scripts/setup.sh first" >&2
    exit 1
  fi
  PY=$VENV/bin/python
  mkdir -p "$ROOT/build"
  # Serialize concurrent invocations (parallel test runs, several shells).
  exec 9>"$ROOT/build/.$BUILD_NAME.lock"
  if command -v flock >/dev/null 2>&1; then
    flock 9
  fi
}

build_current() {
  local stamp=$1 want=$2 file
  shift 2
  [ "$force" = 0 ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] || return 1
  for file in "$@"; do
    [ -f "$file" ] || return 1
  done
}

build_colcon() {
  local stamp=$1 want=$2 what=$3 start
  shift 3
  start=$(date +%s)
  rm -f "$stamp"
  # The build sees only the venv as underlay (not a previous install/ of this workspace).
  # The venv's bin must come first so that colcon/cmake pick its python.
  env -u PYTHONPATH \
    PATH="$VENV/bin:$PATH" \
    VIRTUAL_ENV="$VENV" \
    AMENT_PREFIX_PATH="$VENV" \
    CMAKE_PREFIX_PATH="$VENV" \
    "$VENV/bin/colcon" --log-base "$ROOT/log" build \
      --build-base "$ROOT/build" \
      --install-base "$ROOT/install" \
      "$@"
  echo "$want" > "$stamp"
  echo "[$BUILD_NAME] done in $(( $(date +%s) - start )) s: $what"
}
