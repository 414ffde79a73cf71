# Fuzz targets (one LLVMFuzzerTestOneInput each). With FORESIGHT_FUZZ (clang, scripts/fuzz.sh)
# they are libFuzzer programs; otherwise they are linked with replay_main.cc and every one
# replays its seed corpus (corpus/<name>) and kept crash inputs (regressions/<name>) as a unit
# test, so the ordinary and the ASan + UBSan trees of scripts/test.sh run them.
find_package(ZLIB REQUIRED)

set(FORESIGHT_FUZZ_TARGETS
  motion_library keypoints bundle scene robot octree session_request train_request upload_request)
set(_libs_motion_library foresight::motion)
set(_libs_keypoints foresight::motion)
set(_libs_bundle foresight::model ZLIB::ZLIB)
set(_libs_scene foresight::planning)
set(_libs_robot foresight::planning)
set(_libs_octree foresight::planning)
set(_libs_session_request foresight::server_lib)
set(_libs_train_request foresight::server_lib)
set(_libs_upload_request foresight::server_lib)

foreach(name IN LISTS FORESIGHT_FUZZ_TARGETS)
  set(target ${name}_fuzzer)
  if(FORESIGHT_FUZZ)
    add_executable(${target} ${name}_fuzzer.cc)
    target_link_options(${target} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(${target} ${name}_fuzzer.cc replay_main.cc)
    add_test(NAME fuzz_corpus_${name}
      COMMAND ${target} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name}
              ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name})
    set_tests_properties(fuzz_corpus_${name} PROPERTIES LABELS unit TIMEOUT 300)
  endif()
  target_include_directories(${target} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${target} PRIVATE ${_libs_${name}})
endforeach()
