add_library(foresight_common INTERFACE)
add_library(foresight::common ALIAS foresight_common)
target_include_directories(foresight_common INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(foresight_common INTERFACE Eigen3::Eigen Threads::Threads)
