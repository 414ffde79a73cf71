# Modules bottom up; each links only the ones listed before it.
foreach(module common motion occupancy prediction model planning eval session experiment)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt AND NOT module IN_LIST FORESIGHT_SKIP_MODULES)
    add_subdirectory(${module})
  endif()
endforeach()
