# badet_demo, the project's main job (README quick start, `cmake --build <dir> --target demo`).
# --features learned runs the TorchScript extractor through badet::torch when it is built
# (badet_feature_source, ../CMakeLists.txt).
add_executable(badet_demo badet_demo.cpp)
target_link_libraries(badet_demo PRIVATE badet::badet badet_feature_source CLI11::CLI11
                                         nlohmann_json::nlohmann_json badet_dev_flags)
add_custom_target(demo COMMAND badet_demo --json ${CMAKE_BINARY_DIR}/badet_demo.json --out ${CMAKE_BINARY_DIR}/demo
                  USES_TERMINAL COMMENT "badet_demo on the fixed simulated benchmark")
if(BADET_BUILD_TESTS)
  # With the observation check: its near band must have observations, a small off-box share and
  # a median error below one cell (the table's columns, docs/benchmarks.md, "OBA's observations
  # against the ground truth").
  add_test(NAME example_badet_demo COMMAND badet_demo --seeds 0-0 --frames 40 --quiet --check-observations)
  set_tests_properties(example_badet_demo PROPERTIES PASS_REGULAR_EXPRESSION
                       "\\[0, 30\\) +[1-9][0-9]* +0\\.0[0-9]+ +[0-9.]+ +[0-9.]+ +0\\.[0-9]+ "
                       FAIL_REGULAR_EXPRESSION "error: ")
  # The convergence check solves some tracklets and reports their distance from the optimum.
  add_test(NAME example_badet_demo_convergence COMMAND badet_demo --seeds 0-0 --frames 40 --quiet --check-convergence)
  set_tests_properties(example_badet_demo_convergence PROPERTIES PASS_REGULAR_EXPRESSION
                       "converged solutions \\(--check-convergence\\): [1-9][0-9]* tracklets"
                       FAIL_REGULAR_EXPRESSION "error: ")
  if(TARGET badet::torch)
    # The learned RoI features run the pipeline (badet_demo --features learned, libtorch).
    add_test(NAME example_badet_demo_learned COMMAND badet_demo --seeds 0-0 --frames 40 --quiet --features learned)
    set_tests_properties(example_badet_demo_learned PROPERTIES PASS_REGULAR_EXPRESSION
                         "RoI features +[0-9.]+ +\\(learned network, libtorch\\)" FAIL_REGULAR_EXPRESSION "error: ")
    # On another grid (the extractor's features_on_grid), with the tracks of the solved tracklets.
    add_test(NAME example_badet_demo_learned_grid
             COMMAND badet_demo --seeds 0-0 --frames 40 --quiet --features learned --grid-rows 8 --grid-cols 10)
    set_tests_properties(example_badet_demo_learned_grid PROPERTIES PASS_REGULAR_EXPRESSION
                         "in the tracklets OBA solved: [1-9][0-9]* tracks, mean [1-9]" FAIL_REGULAR_EXPRESSION "error: ")
  endif()
  # The two figures are written (the bird's-eye view needs a refined tracklet in the first seed).
  add_test(NAME example_badet_demo_pictures
           COMMAND badet_demo --seeds 0-0 --frames 40 --quiet --out ${CMAKE_CURRENT_BINARY_DIR}/pictures)
  set_tests_properties(example_badet_demo_pictures PROPERTIES PASS_REGULAR_EXPRESSION
                       "picture: [^\n]*bev_tracklets\\.svg\npicture: [^\n]*pr_curves\\.svg"
                       FAIL_REGULAR_EXPRESSION "error: ")
endif()
