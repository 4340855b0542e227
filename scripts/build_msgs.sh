#!/usr/bin/env bash
# Builds the interface package shimmy_msgs (msg_defs/) with colcon into <repo>/build,
# <repo>/install (logs in <repo>/log), using the project's .venv (ROS 2 Kilted from pip wheels).
# Also builds tf2_msgs (only TFMessage, the type of /tf; msg_defs/vendor/tf2_msgs) unless the venv
# or a ROS install on AMENT_PREFIX_PATH already provides tf2_msgs: then the system's one is used.
# Idempotent: skips the build when a stamp of msg_defs' contents (and of this script) matches
# the one written by the last successful build. No network needed.
#   bash scripts/build_msgs.sh           # build if needed
#   bash scripts/build_msgs.sh --force   # rebuild even if the stamp matches
set -euo pipefail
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
  echo "[build_msgs] no virtual environment at $VENV: run scripts/setup.sh first" >&2
  exit 1
fi
PY=$VENV/bin/python
COLCON=$VENV/bin/colcon

stamp=$ROOT/install/shimmy_msgs/.msg_defs.sha256
marker=$ROOT/install/shimmy_msgs/share/ament_index/resource_index/packages/shimmy_msgs
tf2_marker=$ROOT/install/tf2_msgs/share/ament_index/resource_index/packages/tf2_msgs

# tf2_msgs: the system's (venv or a ROS install on AMENT_PREFIX_PATH, not this workspace's install/)
# if there is one, else the vendored copy.
system_tf2=""
IFS=: read -r -a _prefixes <<< "$VENV:${AMENT_PREFIX_PATH:-}"
for _p in "${_prefixes[@]}"; do
  case "$_p" in ""|"$ROOT"/install|"$ROOT"/install/*) continue ;; esac
  if [ -f "$_p/share/tf2_msgs/msg/TFMessage.msg" ]; then
    system_tf2=$_p
    break
  fi
done
base_paths=("$ROOT/msg_defs")
if [ -z "$system_tf2" ]; then
  base_paths+=("$ROOT/msg_defs/vendor/tf2_msgs")
fi

# Stamp: every file of the package except its README, by relative path, plus this script.
compute_stamp() {
  {
    (cd "$ROOT" && find msg_defs -type f ! -name 'README*' -print0 | LC_ALL=C sort -z \
      | xargs -0 sha256sum)
    sha256sum "$ROOT/scripts/build_msgs.sh" | cut -d' ' -f1
    readlink -f "$PY"
    echo "system tf2_msgs: ${system_tf2:-none}"
  } | sha256sum | cut -d' ' -f1
}

mkdir -p "$ROOT/build"
# Serialize concurrent invocations (parallel test runs, several shells).
exec 9>"$ROOT/build/.build_msgs.lock"
if command -v flock >/dev/null 2>&1; then
  flock 9
fi

want=$(compute_stamp)
if [ "$force" = 0 ] && [ -f "$stamp" ] && [ -f "$marker" ] && [ "$(cat "$stamp")" = "$want" ] \
    && { [ -n "$system_tf2" ] || [ -f "$tf2_marker" ]; }; then
  echo "[build_msgs] shimmy_msgs is up to date (install/shimmy_msgs)"
  exit 0
fi

if [ -n "$system_tf2" ]; then
  echo "[build_msgs] building shimmy_msgs with colcon (tf2_msgs from $system_tf2)"
else
  echo "[build_msgs] building shimmy_msgs and the vendored tf2_msgs with colcon"
fi
start=$(date +%s)
rm -f "$stamp"
# The build sees only the venv as underlay (not a previous install/ of this workspace).
# The venv's bin must come first so that colcon/cmake pick its python.
env -u PYTHONPATH \
  PATH="$VENV/bin:$PATH" \
  VIRTUAL_ENV="$VENV" \
  AMENT_PREFIX_PATH="$VENV" \
  CMAKE_PREFIX_PATH="$VENV" \
  "$COLCON" --log-base "$ROOT/log" build \
    --base-paths "${base_paths[@]}" \
    --build-base "$ROOT/build" \
    --install-base "$ROOT/install" \
    --event-handlers status- \
    --cmake-args -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF
echo "$want" > "$stamp"
echo "[build_msgs] done in $(( $(date +%s) - start )) s: install/shimmy_msgs${system_tf2:+}$([ -z "$system_tf2" ] && echo ", install/tf2_msgs")"
