# ransac_eval: badet's RANSAC estimators on the real image pairs of ../shared/data/ransac, side by
# side with OpenCV's findHomography / findFundamentalMat when OpenCV is installed (optional: the
# peers are compiled in only when find_package finds it; the headers never depend on it).
find_package(OpenCV QUIET COMPONENTS core calib3d)
if(OpenCV_FOUND)
  add_executable(ransac_eval ransac_eval.cpp peers_opencv.cpp)
  target_include_directories(ransac_eval SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(ransac_eval PRIVATE ${OpenCV_LIBS})
  message(STATUS "badet: ransac_eval compares against OpenCV ${OpenCV_VERSION}")
else()
  add_executable(ransac_eval ransac_eval.cpp peers_none.cpp)
  message(STATUS "badet: ransac_eval without OpenCV (not found): no peer comparison")
endif()
target_link_libraries(ransac_eval PRIVATE badet::badet CLI11::CLI11 nlohmann_json::nlohmann_json badet_dev_flags)

if(BADET_BUILD_TESTS)
  add_test(NAME example_ransac_eval COMMAND ransac_eval --json --repeats 3 ${BADET_DATA_DIR}/ransac)
  set_tests_properties(example_ransac_eval PROPERTIES ENVIRONMENT "BADET_DATA_DIR=${BADET_DATA_DIR}"
                       SKIP_RETURN_CODE 2)
endif()
