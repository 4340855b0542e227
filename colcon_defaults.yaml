# Read by colcon (colcon-defaults) when it runs in this directory. The repository root is itself
# the ament_python package shimmy_ros, and colcon does not crawl below a directory that is a
# package, so the interface package in msg_defs/ is named as a second base path: a plain
# `colcon build` here builds shimmy_msgs and shimmy_ros. Equivalent explicit command:
#   colcon build --base-paths . msg_defs
build:
  base-paths: [".", "msg_defs"]
test:
  base-paths: [".", "msg_defs"]
list:
  base-paths: [".", "msg_defs"]
info:
  base-paths: [".", "msg_defs"]
graph:
  base-paths: [".", "msg_defs"]
