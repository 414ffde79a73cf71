# Modules bottom up; each links only the ones listed before it.
foreach(module common motion occupancy prediction model planning session eval)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
