# shellcheck shell=bash
# Environment of the shimmy_ros project. Source it (bash) before every command or test:
#   source scripts/env.sh
# - activates .venv (ROS 2 Kilted from pip wheels);
# - AMENT_PREFIX_PATH: install/shimmy_ros (if built with colcon), install/shimmy_msgs,
#   install/tf2_msgs (if built), .venv;
# - PYTHONPATH and LD_LIBRARY_PATH so that `import shimmy_msgs.msg` works in fresh processes;
# - RMW_IMPLEMENTATION=rmw_fastrtps_cpp and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set.
# The ros_wheels_bootstrapper .pth of the wheels makes every Python start re-exec itself once
# with LD_LIBRARY_PATH extended by the wheels' .libs folders, unless
# _ROS_WHEELS_BOOTSTRAP_COMPLETE=1. This file puts those same folders on LD_LIBRARY_PATH and sets
# the guard, so Python starts once (faster, and LD_LIBRARY_PATH keeps a defined order).
# Safe to source twice and from scripts running with `set -u`; changes no shell options.

_shimmy_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

if [ ! -f "$_shimmy_root/.venv/bin/activate" ]; then
  echo "env.sh: no .venv in $_shimmy_root: run scripts/setup.sh first" >&2
  unset _shimmy_root
  return 1 2>/dev/null || exit 1
fi
if [ "${VIRTUAL_ENV:-}" != "$_shimmy_root/.venv" ]; then
  # shellcheck disable=SC1091
  . "$_shimmy_root/.venv/bin/activate"
fi

# _shimmy_prepend VAR DIR: put DIR first in the colon list VAR, removing other copies of it.
_shimmy_prepend() {
  local var=$1 dir=$2 old new="" part
  old=${!var:-}
  local IFS=:
  for part in $old; do
    if [ -n "$part" ] && [ "$part" != "$dir" ]; then
      new=${new:+$new:}$part
    fi
  done
  export "$var=$dir${new:+:$new}"
}

_shimmy_site=""
for _d in "$VIRTUAL_ENV"/lib/python3*/site-packages; do
  [ -d "$_d" ] && _shimmy_site=$_d
done

# Libraries: the venv's lib, the wheels' vendored libs, then shimmy_msgs (prepended last = first).
_shimmy_prepend LD_LIBRARY_PATH "$VIRTUAL_ENV/lib"
if [ -n "$_shimmy_site" ]; then
  for _d in "$_shimmy_site"/ros_*.libs; do
    [ -d "$_d" ] && _shimmy_prepend LD_LIBRARY_PATH "$(cd "$_d" && pwd -P)"
  done
fi
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

_shimmy_prepend AMENT_PREFIX_PATH "$VIRTUAL_ENV"
if [ -d "$_shimmy_root/install/shimmy_msgs" ]; then
  _shimmy_prepend AMENT_PREFIX_PATH "$_shimmy_root/install/shimmy_msgs"
  _shimmy_prepend LD_LIBRARY_PATH "$_shimmy_root/install/shimmy_msgs/lib"
  for _d in "$_shimmy_root"/install/shimmy_msgs/lib/python3*/site-packages; do
    [ -d "$_d" ] && _shimmy_prepend PYTHONPATH "$_d"
  done
else
  echo "env.sh: shimmy_msgs is not built yet: run scripts/build_msgs.sh" >&2
fi
# tf2_msgs (type of /tf), built by scripts/build_msgs.sh only where no ROS install provides it.
if [ -d "$_shimmy_root/install/tf2_msgs" ]; then
  _shimmy_prepend AMENT_PREFIX_PATH "$_shimmy_root/install/tf2_msgs"
  _shimmy_prepend LD_LIBRARY_PATH "$_shimmy_root/install/tf2_msgs/lib"
  for _d in "$_shimmy_root"/install/tf2_msgs/lib/python3*/site-packages; do
    [ -d "$_d" ] && _shimmy_prepend PYTHONPATH "$_d"
  done
fi
# Only the share/ (config, launch, ament index) of a colcon-built shimmy_ros is used; the Python
# package itself comes from the editable install (pip install -e .), so it is not put on PYTHONPATH.
if [ -d "$_shimmy_root/install/shimmy_ros" ]; then
  _shimmy_prepend AMENT_PREFIX_PATH "$_shimmy_root/install/shimmy_ros"
fi

export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export SHIMMY_ROOT=$_shimmy_root

unset _shimmy_root _shimmy_site _d
unset -f _shimmy_prepend
