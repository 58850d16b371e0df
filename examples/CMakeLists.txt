find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json 3 CONFIG REQUIRED)
# stb (Debian libstb-dev) reads and writes PNG images: headers in stb/, implementations in libstb.
find_path(BADET_STB_INCLUDE_DIR stb/stb_image.h REQUIRED)
find_library(BADET_STB_LIBRARY stb REQUIRED)
add_library(badet_stb INTERFACE)
target_include_directories(badet_stb SYSTEM INTERFACE ${BADET_STB_INCLUDE_DIR})
target_link_libraries(badet_stb INTERFACE ${BADET_STB_LIBRARY})

# The learned RoI features of badet_demo and kitti_frames_match (--features learned): the
# TorchScript extractor through badet::torch where it is built, an error where it is not, behind
# one function (feature_source/feature_source.hpp), so that those programs compile the same either way.
if(TARGET badet::torch)
  add_library(badet_feature_source STATIC feature_source/feature_source_torch.cpp)
  target_link_libraries(badet_feature_source PUBLIC badet::torch)
  target_compile_definitions(badet_feature_source PRIVATE BADET_EXTRACTOR_FILE="${BADET_EXTRACTOR_FILE}")
else()
  add_library(badet_feature_source STATIC feature_source/feature_source_none.cpp)
endif()
target_include_directories(badet_feature_source PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/feature_source)
target_link_libraries(badet_feature_source PUBLIC badet::badet PRIVATE badet_dev_flags)
set(badet_feature_source_users kitti_frames_match)

# One program per examples/*.cpp, with CLI11 for options and nlohmann-json for --json output.
# A name containing "_ceres", "_nlopt" or "_torch" links that backend ("_torch" ones default to
# the committed TorchScript extractor, python/badet/data/). Subfolders with their own
# CMakeLists.txt (examples with other dependencies) are added too; consumer/ is a separate
# project built against the installed package.
file(GLOB badet_example_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
foreach(src IN LISTS badet_example_sources)
  get_filename_component(name ${src} NAME_WE)
  badet_backends_of(${name} extra available)
  if(NOT available)
    message(STATUS "badet: example ${name} skipped (needs ${extra})")
    list(REMOVE_ITEM badet_example_sources ${src})
    continue()
  endif()
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE badet::badet badet_fixtures CLI11::CLI11 nlohmann_json::nlohmann_json badet_stb badet_dev_flags
                                        ${extra})
  if(name IN_LIST badet_feature_source_users)
    target_link_libraries(${name} PRIVATE badet_feature_source)
  endif()
  if(name MATCHES "_torch")
    target_compile_definitions(${name} PRIVATE BADET_EXTRACTOR_FILE="${BADET_EXTRACTOR_FILE}")
  endif()
endforeach()

file(GLOB badet_example_dirs LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir IN LISTS badet_example_dirs)
  get_filename_component(name ${dir} NAME)
  if(IS_DIRECTORY ${dir} AND EXISTS ${dir}/CMakeLists.txt AND NOT name STREQUAL "consumer")
    add_subdirectory(${dir})
  endif()
endforeach()

# Example runs as tests: each examples/*.cpp may have a line `// ctest: <args>`; exit code 2
# means "data not found" and counts as skipped.
if(BADET_BUILD_TESTS)
  foreach(src IN LISTS badet_example_sources)
    get_filename_component(name ${src} NAME_WE)
    file(STRINGS ${src} ctest_lines REGEX "^// ctest: ")
    set(i 0)
    foreach(line IN LISTS ctest_lines)
      string(REGEX REPLACE "^// ctest: " "" args "${line}")
      separate_arguments(args UNIX_COMMAND "${args}")
      add_test(NAME example_${name}_${i} COMMAND ${name} ${args} WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
      set_tests_properties(example_${name}_${i} PROPERTIES ENVIRONMENT "BADET_DATA_DIR=${BADET_DATA_DIR}"
                           SKIP_RETURN_CODE 2)
      math(EXPR i "${i} + 1")
    endforeach()
  endforeach()
endif()

# kitti_frames_match with the learned features on the grid they were trained for (the pipeline's
# 12 x 16): it must match the real frames with a median ground-truth epipolar error below 1 px
# (docs/benchmarks.md, "Dense features and matching"). "_torch" in the name puts it in CI's torch stage.
if(BADET_BUILD_TESTS AND TARGET badet::torch)
  add_test(NAME example_kitti_frames_match_torch
           COMMAND kitti_frames_match ${BADET_DATA_DIR}/kitti-frames/0001 --features learned --rows 12 --cols 16)
  set_tests_properties(example_kitti_frames_match_torch PROPERTIES SKIP_RETURN_CODE 2 PASS_REGULAR_EXPRESSION
                       "overall: [^\n]*median epipolar error 0\\.[0-9]+ px")
endif()
