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
# shellcheck source=scripts/_build_common.sh
. "$(dirname "${BASH_SOURCE[0]}")/_build_common.sh"
build_start build_package "$@"

stamp=$ROOT/install/shimmy_ros/.package.sha256
marker=$ROOT/install/shimmy_ros/share/ament_index/resource_index/packages/shimmy_ros

compute_stamp() {
  {
    sha256sum pyproject.toml setup.py setup.cfg package.xml resource/shimmy_ros scripts/build_package.sh \
      scripts/_build_common.sh
    (LC_ALL=C ls config/*.yaml launch/*.py)
    readlink -f "$PY"
  } | sha256sum | cut -d' ' -f1
}

want=$(compute_stamp)
if build_current "$stamp" "$want" "$marker"; then
  echo "[build_package] shimmy_ros is up to date (install/shimmy_ros)"
  exit 0
fi
echo "[build_package] installing shimmy_ros with colcon (install/shimmy_ros)"
build_colcon "$stamp" "$want" install/shimmy_ros \
  --paths "$ROOT" \
  --symlink-install \
  --event-handlers status- console_start_end-
