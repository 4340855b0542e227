cmake_minimum_required(VERSION 3.20)
project(shimmy_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/BodyState.msg"
  "msg/NesStates.msg"
  "msg/ShimmyEstimate.msg"
  "msg/StepAck.msg"
  "msg/SteeringCommand.msg"
  "msg/WheelStates.msg"
  "srv/Kick.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

# Workaround for the ROS 2 pip wheels (ros-*-msgs): their exported
# <dep>::<dep>__rosidl_generator_py targets carry include directories of the machine the
# wheels were built on (e.g. /opt/python/cp311-cp311/include/python3.11), and CMake refuses
# to generate with "Imported target ... includes non-existent path". Drop the entries that do
# not exist. Generation happens after configure, so fixing the targets here (after
# rosidl_generate_interfaces, which also finds service_msgs for the .srv) covers every
# dependency. On a normal ROS install all paths exist and nothing changes.
get_property(_shimmy_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _shimmy_imported)
  if(NOT _target MATCHES "__rosidl_generator_py$")
    continue()
  endif()
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _dirs)
    continue()
  endif()
  set(_kept "")
  foreach(_dir IN LISTS _dirs)
    if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
      list(APPEND _kept "${_dir}")
    else()
      message(STATUS "shimmy_msgs: dropping non-existent include dir '${_dir}' of ${_target}")
    endif()
  endforeach()
  set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
