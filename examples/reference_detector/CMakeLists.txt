# The reference detector (a header): the example binding of badet's Detector concept, used by
# badet_demo.
add_library(badet_reference_detector INTERFACE)
target_include_directories(badet_reference_detector INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(badet_reference_detector INTERFACE badet::badet)
