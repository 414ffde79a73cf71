cmake_minimum_required(VERSION 3.25)
project(foresight VERSION 0.1.0 LANGUAGES CXX)

# Release unless the caller chose otherwise (single-config generators only).
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(FORESIGHT_BUILD_TESTS "Build the unit tests" ON)
option(FORESIGHT_BUILD_BENCHMARKS "Build the Google Benchmark programs in bench/" OFF)
option(FORESIGHT_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(FORESIGHT_WERROR "Treat compiler warnings as errors" OFF)
set(FORESIGHT_SKIP_MODULES "" CACHE STRING "Modules (and their tests) left out of this build, e.g. planning;eval")
option(FORESIGHT_BUILD_SERVER "Build the gRPC API (proto/), foresight-server and the client's RPC commands" ON)
option(FORESIGHT_FUZZ "Build the fuzz targets of fuzz/ as libFuzzer programs with ASan + UBSan (clang; scripts/fuzz.sh)" OFF)

add_compile_options(-Wall -Wextra)
if(FORESIGHT_WERROR)
  add_compile_options(-Werror)
endif()
if(FORESIGHT_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(FORESIGHT_FUZZ)
  # Coverage instrumentation everywhere; only the fuzz programs link libFuzzer's main.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 CONFIG REQUIRED)
find_package(octomap CONFIG REQUIRED)
find_package(fcl CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
find_package(urdfdom CONFIG REQUIRED)   # liburdfdom-dev: URDF parsing (core/planning)
find_package(assimp CONFIG REQUIRED)    # libassimp-dev: collision meshes (core/planning)

if(FORESIGHT_BUILD_SERVER)
  find_package(Protobuf REQUIRED)      # CMake's FindProtobuf module: Debian ships no protobuf-config.cmake
  find_package(gRPC CONFIG REQUIRED)   # from libgrpc-dev; needs protobuf-compiler-grpc installed
endif()

# The real recordings (never part of the repository): beside the source tree, or beside the
# directory holding it (a git worktree); tests that need them skip when they are absent.
set(_foresight_data "${PROJECT_SOURCE_DIR}/../shared/data/mainprice2013")
if(NOT EXISTS "${_foresight_data}" AND EXISTS "${PROJECT_SOURCE_DIR}/../../shared/data/mainprice2013")
  set(_foresight_data "${PROJECT_SOURCE_DIR}/../../shared/data/mainprice2013")
endif()
get_filename_component(_foresight_data "${_foresight_data}" ABSOLUTE)
set(FORESIGHT_DATA_DIR "${_foresight_data}" CACHE PATH "Directory of the mainprice2013 recordings")

add_subdirectory(core)
if(FORESIGHT_BUILD_SERVER)
  add_subdirectory(proto)
endif()
add_subdirectory(client)
if(FORESIGHT_BUILD_SERVER)
  add_subdirectory(server)
endif()

if(FORESIGHT_BUILD_TESTS)
  enable_testing()
  find_package(GTest CONFIG REQUIRED)
  include(GoogleTest)
  add_subdirectory(tests)
endif()

# Fuzz targets: libFuzzer programs with FORESIGHT_FUZZ, else corpus replays among the tests.
if(FORESIGHT_BUILD_SERVER AND (FORESIGHT_FUZZ OR FORESIGHT_BUILD_TESTS))
  add_subdirectory(fuzz)
endif()

if(FORESIGHT_BUILD_BENCHMARKS)
  find_package(benchmark CONFIG REQUIRED)
  add_subdirectory(bench)
endif()
