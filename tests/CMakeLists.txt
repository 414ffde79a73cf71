# The real recordings live beside the repository; tests that need them skip when absent.
get_filename_component(FORESIGHT_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data/mainprice2013" ABSOLUTE)

# foresight_add_test(NAME name SOURCES ... LIBS ...): one GoogleTest executable per module.
function(foresight_add_test)
  cmake_parse_arguments(T "" "NAME" "SOURCES;LIBS" ${ARGN})
  add_executable(${T_NAME} ${T_SOURCES})
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main GTest::gmock)
  target_include_directories(${T_NAME} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(${T_NAME} PRIVATE
    FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
    FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${T_NAME} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)
endfunction()

foreach(module motion occupancy prediction model planning session experiment eval client)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt AND NOT module IN_LIST FORESIGHT_SKIP_MODULES)
    add_subdirectory(${module})
  endif()
endforeach()
if(FORESIGHT_BUILD_SERVER)
  add_subdirectory(server)
  add_subdirectory(deploy)
endif()
