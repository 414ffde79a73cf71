# Writing the commands' output files (shared with the replay report).
add_library(foresight_client_output STATIC output.cc)
add_library(foresight::client_output ALIAS foresight_client_output)
target_include_directories(foresight_client_output PUBLIC ${PROJECT_SOURCE_DIR})

add_executable(foresight
  main.cc
  progress.cc
  summary.cc
  synth.cc
  train.cc
  eval.cc
  experiment.cc
  bench_tick.cc
  robot.cc
)
target_include_directories(foresight PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(foresight PRIVATE foresight::model foresight::motion foresight::eval
  foresight::planning foresight::client_output CLI11::CLI11)
# `foresight experiment`: the paper's experiments, with the default scenes and recordings' paths.
target_link_libraries(foresight PRIVATE foresight::experiment)
set_source_files_properties(experiment.cc PROPERTIES COMPILE_DEFINITIONS
  "FORESIGHT_DEFAULT_DATA_DIR=\"${FORESIGHT_DATA_DIR}\";FORESIGHT_SCENES_DIR=\"${PROJECT_SOURCE_DIR}/scenes\"")
# `foresight bench tick`: the default scenes' directory, absolute (__FILE__ is relative to the
# build directory under Ninja, so it names no directory at run time).
set_source_files_properties(bench_tick.cc PROPERTIES COMPILE_DEFINITIONS
  "FORESIGHT_SCENES_DIR=\"${PROJECT_SOURCE_DIR}/scenes\"")
# RPC subcommands (probe, replay) when the gRPC API is built.
if(TARGET foresight::proto)
  target_sources(foresight PRIVATE probe.cc replay.cc rpc_channel.cc)
  target_link_libraries(foresight PRIVATE foresight::proto gRPC::grpc++ foresight::report)
  set_source_files_properties(replay.cc PROPERTIES COMPILE_DEFINITIONS
    "FORESIGHT_SCENES_DIR=\"${PROJECT_SOURCE_DIR}/scenes\"")
  target_compile_definitions(foresight PRIVATE FORESIGHT_HAVE_GRPC)
endif()

# The replay report (report.cc + the page in web/, three.js inlined). three.js comes from npm at
# build time into the build tree, pinned to 0.159.0: the last release whose package ships the
# classic script build/three.min.js (global THREE). r160 removed it; the npm package now ships
# only ES modules (three.module.js importing three.core.js), which a page opened from file://
# cannot import. FORESIGHT_THREE_JS may name a local copy instead (offline builds).
set(FORESIGHT_THREE_VERSION 0.159.0)
set(FORESIGHT_THREE_JS "" CACHE FILEPATH "three.min.js (classic build) to embed instead of npm's")
set(_web ${CMAKE_CURRENT_SOURCE_DIR}/web)
set(_assets_cc ${CMAKE_CURRENT_BINARY_DIR}/web/report_assets.cc)
find_program(FORESIGHT_NPM npm)
if(FORESIGHT_THREE_JS)
  set(_three ${FORESIGHT_THREE_JS})
elseif(FORESIGHT_NPM)
  set(_three_dir ${CMAKE_CURRENT_BINARY_DIR}/web/npm)
  set(_three ${_three_dir}/node_modules/three/build/three.min.js)
  add_custom_command(
    OUTPUT ${_three}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_three_dir}
    COMMAND ${FORESIGHT_NPM} install --prefix ${_three_dir} --no-audit --no-fund --no-save
            --loglevel=error three@${FORESIGHT_THREE_VERSION}
    COMMENT "npm install three@${FORESIGHT_THREE_VERSION} (for report.html)"
    VERBATIM)
else()
  message(WARNING "npm not found: report.html will have no 3-D view (install npm or set FORESIGHT_THREE_JS)")
  set(_three "")
endif()
add_custom_command(
  OUTPUT ${_assets_cc}
  COMMAND ${CMAKE_COMMAND} -DOUT=${_assets_cc} -DHTML=${_web}/report.html -DJS=${_web}/report.js
          -DTHREE=${_three} -DTHREE_VERSION=${FORESIGHT_THREE_VERSION} -P ${_web}/embed.cmake
  DEPENDS ${_web}/embed.cmake ${_web}/report.html ${_web}/report.js ${_three}
  COMMENT "Embedding the report page's assets"
  VERBATIM)
add_library(foresight_report STATIC report.cc ${_assets_cc})
add_library(foresight::report ALIAS foresight_report)
target_include_directories(foresight_report PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(foresight_report
  PUBLIC foresight::planning foresight::motion nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE foresight::client_output)
