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
# shellcheck source=scripts/_build_common.sh
. "$(dirname "${BASH_SOURCE[0]}")/_build_common.sh"
build_start build_msgs "$@"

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
markers=("$marker")
if [ -z "$system_tf2" ]; then
  base_paths+=("$ROOT/msg_defs/vendor/tf2_msgs")
  markers+=("$tf2_marker")
fi

# Stamp: every file of the package except its README, by relative path, plus the build scripts.
compute_stamp() {
  {
    (cd "$ROOT" && find msg_defs -type f ! -name 'README*' -print0 | LC_ALL=C sort -z \
      | xargs -0 sha256sum)
    sha256sum "$ROOT/scripts/build_msgs.sh" "$ROOT/scripts/_build_common.sh" | cut -d' ' -f1
    readlink -f "$PY"
    echo "system tf2_msgs: ${system_tf2:-none}"
  } | sha256sum | cut -d' ' -f1
}

want=$(compute_stamp)
if build_current "$stamp" "$want" "${markers[@]}"; then
  echo "[build_msgs] shimmy_msgs is up to date (install/shimmy_msgs)"
  exit 0
fi

if [ -n "$system_tf2" ]; then
  echo "[build_msgs] building shimmy_msgs with colcon (tf2_msgs from $system_tf2)"
else
  echo "[build_msgs] building shimmy_msgs and the vendored tf2_msgs with colcon"
fi
built=install/shimmy_msgs
[ -n "$system_tf2" ] || built+=", install/tf2_msgs"
build_colcon "$stamp" "$want" "$built" \
  --base-paths "${base_paths[@]}" \
  --event-handlers status- \
  --cmake-args -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF
