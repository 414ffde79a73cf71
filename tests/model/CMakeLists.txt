find_package(ZLIB REQUIRED)
foresight_add_test(NAME model_test
  SOURCES model_test.cc ../testing/malloc_counter.cc
  LIBS foresight::model nlohmann_json::nlohmann_json ZLIB::ZLIB
)
