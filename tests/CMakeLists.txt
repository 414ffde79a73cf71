# The real recordings: FORESIGHT_DATA_DIR (the top-level CMakeLists.txt finds them).
# The robot descriptions of other projects (Panda, UR3e, iiwa14) sit beside the recordings
# (shared/robots); tests that need them skip when absent.
get_filename_component(FORESIGHT_SHARED_ROBOTS_DIR "${FORESIGHT_DATA_DIR}/../../robots" ABSOLUTE)

# foresight_add_test(NAME name SOURCES ... LIBS ...): one GoogleTest executable per module.
function(foresight_add_test)
  cmake_parse_arguments(T "" "NAME" "SOURCES;LIBS" ${ARGN})
  add_executable(${T_NAME} ${T_SOURCES})
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main GTest::gmock)
  target_include_directories(${T_NAME} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(${T_NAME} PRIVATE
    FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
    FORESIGHT_SHARED_ROBOTS_DIR="${FORESIGHT_SHARED_ROBOTS_DIR}"
    FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${T_NAME} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)
endfunction()

foreach(module common motion occupancy prediction model planning session experiment eval client)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt AND NOT module IN_LIST FORESIGHT_SKIP_MODULES)
    add_subdirectory(${module})
  endif()
endforeach()
if(FORESIGHT_BUILD_SERVER)
  # The balancer tests (tests/deploy, and the Python client's) run Debian's nginx with the shipped
  # deploy/nginx/ configuration; scripts/install-deps.sh installs it. Without it the scale-out
  # promises would go untested, so its absence stops the configuration.
  find_program(FORESIGHT_NGINX nginx PATHS /usr/sbin /usr/local/sbin)
  if(NOT FORESIGHT_NGINX)
    message(FATAL_ERROR "nginx not found: the balancer tests need it (scripts/install-deps.sh "
                        "installs Debian's nginx-light)")
  endif()
  add_subdirectory(server)
  add_subdirectory(deploy)
endif()
