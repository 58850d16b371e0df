# A project that uses an installed badet through find_package, as a downstream user would; CI
# builds it against an install prefix. Its program is the README's C++ example.
cmake_minimum_required(VERSION 3.25)
project(badet_consumer LANGUAGES CXX)

find_package(badet 0.1 REQUIRED COMPONENTS ceres)

include(${CMAKE_CURRENT_LIST_DIR}/../../cmake/badetReadmeExample.cmake)
badet_readme_example(${CMAKE_CURRENT_LIST_DIR}/../../README.md cpp ${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp)
add_executable(readme_example ${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp)
target_link_libraries(readme_example PRIVATE badet::badet)

# The opt-in Ceres backend component resolves to a target that brings Ceres along.
add_executable(ceres_backend ceres_backend.cpp)
target_link_libraries(ceres_backend PRIVATE badet::ceres)
