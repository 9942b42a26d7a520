# Workaround for the ros-jazzy-* PyPI wheels (applied by tools/build_interfaces.sh only when needed):
# their exported CMake targets (std_msgs, geometry_msgs, builtin_interfaces, service_msgs, ...
# <pkg>::<pkg>__rosidl_generator_py) carry the wheel build machine's include path
# /opt/python/cp311-cp311/include/python3.11 (and its numpy include). CMake refuses imported targets
# whose include directories do not exist. At the end of configuring the top directory we rewrite
# those paths to this interpreter's Python and numpy include directories.
set(_GEMOCC_BAD_PREFIX "/opt/python/cp311-cp311")

function(_gemocc_fix_imported_includes)
  execute_process(
    COMMAND "${GEMOCC_PYTHON}" -c "import sysconfig, numpy; print(sysconfig.get_paths()['include'] + ';' + numpy.get_include())"
    OUTPUT_VARIABLE _incs OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
  list(GET _incs 0 _py_inc)
  list(GET _incs 1 _np_inc)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_t IN LISTS _targets)
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs AND "${_dirs}" MATCHES "${_GEMOCC_BAD_PREFIX}")
      set(_new "")
      foreach(_d IN LISTS _dirs)
        if(_d MATCHES "^${_GEMOCC_BAD_PREFIX}/include/python")
          list(APPEND _new "${_py_inc}")
        elseif(_d MATCHES "^${_GEMOCC_BAD_PREFIX}/.*numpy")
          list(APPEND _new "${_np_inc}")
        else()
          list(APPEND _new "${_d}")
        endif()
      endforeach()
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new}")
      message(STATUS "gem_occ: rewrote wheel include dirs of ${_t}")
    endif()
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _gemocc_fix_imported_includes)
