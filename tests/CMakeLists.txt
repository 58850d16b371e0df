find_package(doctest REQUIRED)

add_library(badet_test_main OBJECT doctest_main.cpp)
target_link_libraries(badet_test_main PUBLIC badet::badet badet_fixtures doctest::doctest badet_dev_flags)

function(badet_add_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE badet_test_main badet::badet doctest::doctest badet_dev_flags ${ARGN})
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES ENVIRONMENT "BADET_DATA_DIR_DEFAULT=${BADET_DATA_DIR}")
endfunction()

# One executable per tests/test_*.cpp. A name containing "_ceres", "_nlopt" or "_torch" links
# that backend and is skipped when the backend is not available; "_torch" tests read the committed
# TorchScript extractor (python/badet/data/).
file(GLOB badet_test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src IN LISTS badet_test_sources)
  get_filename_component(name ${src} NAME_WE)
  badet_backends_of(${name} extra available)
  if(available)
    badet_add_test(${name} ${extra})
    if(name MATCHES "_torch")
      target_compile_definitions(${name} PRIVATE BADET_EXTRACTOR_FILE="${BADET_EXTRACTOR_FILE}")
    endif()
  else()
    message(STATUS "badet: ${name} skipped (needs ${extra})")
  endif()
endforeach()

# The README's C++ example, compiled and run exactly as printed.
include(${PROJECT_SOURCE_DIR}/cmake/badetReadmeExample.cmake)
badet_readme_example(${PROJECT_SOURCE_DIR}/README.md cpp ${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp)
add_executable(readme_example ${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp)
target_link_libraries(readme_example PRIVATE badet::badet badet_dev_flags)
add_test(NAME readme_example COMMAND readme_example)

# The layering rule of docs/conventions.md: no header includes another area on its own or a higher layer.
add_test(NAME layering COMMAND ${CMAKE_COMMAND} -DBADET_INCLUDE_DIR=${PROJECT_SOURCE_DIR}/include
                                -P ${PROJECT_SOURCE_DIR}/cmake/check_layers.cmake)
# The same check on a tree where geometry/ includes pipeline/ must report that include.
add_test(NAME layering_detects_violation
         COMMAND ${CMAKE_COMMAND} -DBADET_INCLUDE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/layering_violation
                 -P ${PROJECT_SOURCE_DIR}/cmake/check_layers.cmake)
set_tests_properties(layering_detects_violation PROPERTIES
  PASS_REGULAR_EXPRESSION "geometry/upward.hpp \\(layer 1\\) includes pipeline/ \\(layer 4\\)")
