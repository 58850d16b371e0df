find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json 3 CONFIG REQUIRED)

add_executable(kitti_geometry kitti_geometry.cpp)
target_link_libraries(kitti_geometry PRIVATE badet::badet CLI11::CLI11 nlohmann_json::nlohmann_json badet_dev_flags)

if(BADET_BUILD_TESTS)
  add_test(NAME example_kitti_geometry COMMAND kitti_geometry --json --seqs 0000,0002
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(example_kitti_geometry PROPERTIES ENVIRONMENT "BADET_DATA_DIR=${BADET_DATA_DIR}"
                       SKIP_RETURN_CODE 2)
endif()
