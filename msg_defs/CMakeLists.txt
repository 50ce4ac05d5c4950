# 3.21: the IMPORTED_TARGETS directory property used by the workaround below.
cmake_minimum_required(VERSION 3.21)
project(dexrl_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/BioTac.msg"
  "msg/BioTacArray.msg"
  "msg/FingertipState.msg"
  "msg/FingertipCommand.msg"
  "msg/TaskState.msg"
  "msg/FeatureSpec.msg"
  "msg/PolicyParams.msg"
  "msg/SafetyStatus.msg"
  "msg/EpisodeSummary.msg"
  "msg/LearnerProgress.msg"
  "msg/HandDynamics.msg"
  "msg/EpisodeSamples.msg"
  "srv/ResetEpisode.srv"
  DEPENDENCIES std_msgs geometry_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# Workaround for the PyPI ROS wheels (see shared/notes/ros2-from-pypi.md): their exported
# <pkg>::<pkg>__rosidl_generator_py targets name the wheel build machine's Python include
# directory, which does not exist here, and CMake refuses such imported targets. Replace any
# non-existent include directory of an imported target with the local Python and NumPy ones.
# It runs last, so that it also sees the targets rosidl_generate_interfaces imported itself
# (service_msgs for the .srv files). On a real ROS install every directory exists and this loop
# changes nothing.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
get_property(_dexrl_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_tgt IN LISTS _dexrl_imported)
  get_target_property(_incs ${_tgt} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _incs)
    continue()
  endif()
  set(_fixed "")
  set(_changed FALSE)
  foreach(_dir IN LISTS _incs)
    if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
      list(APPEND _fixed "${_dir}")
    else()
      set(_changed TRUE)
    endif()
  endforeach()
  if(_changed)
    list(APPEND _fixed ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
    list(REMOVE_DUPLICATES _fixed)
    set_target_properties(${_tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
  endif()
endforeach()

