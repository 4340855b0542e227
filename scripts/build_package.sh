#!/usr/bin/env bash
# Installs the ament_python package shimmy_ros (the repository root) with colcon into
# <repo>/install/shimmy_ros, the layout `ros2 run` and `ros2 launch` use:
#   install/shimmy_ros/lib/shimmy_ros/<executable>                       (ros2 run shimmy_ros <exe>)
#   install/shimmy_ros/share/ament_index/resource_index/packages/shimmy_ros  (the ament index)
#   install/shimmy_ros/share/shimmy_ros/{package.xml,config/,launch/}     (ros2 launch, params files)
# scripts/env.sh puts install/shimmy_ros on AMENT_PREFIX_PATH. --symlink-install: config/, launch/
# and the Python package are links to the checkout, so edits need no rebuild; the build is
# repeated only when the package's build files or its list of data files change (a stamp).
#   bash scripts/build_package.sh           # build if needed
#   bash scripts/build_package.sh --force   # rebuild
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
  echo "[build_package] no virtual environment at $VENV: run scripts/setup.sh first" >&2
  exit 1
fi
PY=$VENV/bin/python
stamp=$ROOT/install/shimmy_ros/.package.sha256
marker=$ROOT/install/shimmy_ros/share/ament_index/resource_index/packages/shimmy_ros

compute_stamp() {
  {
    sha256sum pyproject.toml setup.py setup.cfg package.xml resource/shimmy_ros scripts/build_package.sh
    (LC_ALL=C ls config/*.yaml launch/*.py)
    readlink -f "$PY"
  } | sha256sum | cut -d' ' -f1
}

mkdir -p "$ROOT/build"
exec 9>"$ROOT/build/.build_package.lock"
if command -v flock >/dev/null 2>&1; then
  flock 9
fi

want=$(compute_stamp)
if [ "$force" = 0 ] && [ -f "$stamp" ] && [ -f "$marker" ] && [ "$(cat "$stamp")" = "$want" ]; then
  echo "[build_package] shimmy_ros is up to date (install/shimmy_ros)"
  exit 0
fi
echo "[build_package] installing shimmy_ros with colcon (install/shimmy_ros)"
start=$(date +%s)
rm -f "$stamp"
env -u PYTHONPATH \
  PATH="$VENV/bin:$PATH" \
  VIRTUAL_ENV="$VENV" \
  AMENT_PREFIX_PATH="$VENV" \
  "$VENV/bin/colcon" --log-base "$ROOT/log" build \
    --paths "$ROOT" \
    --build-base "$ROOT/build" \
    --install-base "$ROOT/install" \
    --symlink-install \
    --event-handlers status- console_start_end-
echo "$want" > "$stamp"
echo "[build_package] done in $(( $(date +%s) - start )) s: install/shimmy_ros"
