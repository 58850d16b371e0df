cmake_minimum_required(VERSION 3.25)
project(badet VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Geometry and optimisation for 3D video object detection (BA-Det)")

include(CMakeDependentOption)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
include(${CMAKE_CURRENT_LIST_DIR}/cmake/badetBackends.cmake)

# Everything beyond the library itself defaults on only when badet is the top-level project.
option(BADET_BUILD_TESTS "Build the doctest suite" ${PROJECT_IS_TOP_LEVEL})
option(BADET_BUILD_BENCHMARKS "Build the Google Benchmark suite" ${PROJECT_IS_TOP_LEVEL})
option(BADET_BUILD_EXAMPLES "Build the examples" ${PROJECT_IS_TOP_LEVEL})
option(BADET_BUILD_PYTHON "Build the Python module badet._core" ${PROJECT_IS_TOP_LEVEL})
option(BADET_INSTALL "Generate the install and package-config rules" ${PROJECT_IS_TOP_LEVEL})
option(BADET_WARNINGS_AS_ERRORS "Treat warnings on badet's own targets as errors" OFF)
option(BADET_SANITIZE "Build badet's own targets with AddressSanitizer and UBSan" OFF)
option(BADET_BUILD_FUZZERS "Build the libFuzzer harnesses of fuzz/ (Clang only)" OFF)

# Real data lives outside the repository; tests and examples that need it skip when it is absent.
set(BADET_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH "Reference data folder (tests and examples)")

find_package(Eigen3 3.4 REQUIRED NO_MODULE)

add_library(badet INTERFACE)
add_library(badet::badet ALIAS badet)
target_compile_features(badet INTERFACE cxx_std_20)
target_include_directories(badet INTERFACE
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(badet INTERFACE Eigen3::Eigen)

# Optional backends: opt-in INTERFACE targets, created only when their dependency is found.
find_package(Ceres 2.1 QUIET)
if(Ceres_FOUND)
  add_library(badet_ceres INTERFACE)
  add_library(badet::ceres ALIAS badet_ceres)
  set_target_properties(badet_ceres PROPERTIES EXPORT_NAME ceres)
  target_link_libraries(badet_ceres INTERFACE badet Ceres::ceres)
endif()

find_package(NLopt 2.7 QUIET)
if(TARGET NLopt::nlopt_cxx)
  set(BADET_NLOPT_TARGET NLopt::nlopt_cxx)
elseif(TARGET NLopt::nlopt)
  set(BADET_NLOPT_TARGET NLopt::nlopt)
endif()
if(BADET_NLOPT_TARGET)
  add_library(badet_nlopt INTERFACE)
  add_library(badet::nlopt ALIAS badet_nlopt)
  set_target_properties(badet_nlopt PROPERTIES EXPORT_NAME nlopt)
  target_link_libraries(badet_nlopt INTERFACE badet ${BADET_NLOPT_TARGET})
endif()
# Learned RoI features through libtorch (Debian's libtorch-dev, or any Torch CMake package): the
# TorchScript extractor that badet.learned exports (include/badet/torch/roi_features.hpp).
# libtorch 1.13's headers are not valid C++20 (std::vector of the incomplete c10::IValue, fixed in
# PyTorch 2.1): GCC 12 accepts them, Clang 14 does not. The backend is built only where a C++20
# program including them compiles.
find_package(Torch QUIET)
if(TARGET torch)
  include(CheckCXXSourceCompiles)
  set(CMAKE_REQUIRED_LIBRARIES torch)
  set(CMAKE_REQUIRED_FLAGS "-std=c++20")
  set(CMAKE_REQUIRED_QUIET ON)
  check_cxx_source_compiles("#include <torch/script.h>\nint main() { return torch::ones({1}).size(0) == 1 ? 0 : 1; }"
                            BADET_TORCH_COMPILES_CXX20)
  unset(CMAKE_REQUIRED_LIBRARIES)
  unset(CMAKE_REQUIRED_FLAGS)
  unset(CMAKE_REQUIRED_QUIET)
  if(NOT BADET_TORCH_COMPILES_CXX20)
    message(STATUS "badet: Torch found, but its headers do not compile as C++20 with this compiler: no badet::torch")
  endif()
endif()
if(TARGET torch AND BADET_TORCH_COMPILES_CXX20)
  add_library(badet_torch INTERFACE)
  add_library(badet::torch ALIAS badet_torch)
  set_target_properties(badet_torch PROPERTIES EXPORT_NAME torch)
  target_link_libraries(badet_torch INTERFACE badet torch)
endif()
# The committed extractor (python/examples/train_roi_features.py), the default of badet's own
# programs that use badet::torch (BADET_EXTRACTOR_FILE in tests/ and examples/).
set(BADET_EXTRACTOR_FILE "${PROJECT_SOURCE_DIR}/python/badet/data/roi_features.torchscript.pt")
if(TARGET badet_torch)
  set(BADET_TORCH_BACKEND 1)
else()
  set(BADET_TORCH_BACKEND 0)
endif()
message(STATUS "badet: Ceres backend ${Ceres_FOUND}, NLopt backend ${NLopt_FOUND}, Torch backend ${BADET_TORCH_BACKEND}")

# Warnings and sanitizers for badet's own executables only; consumers' flags are never touched.
add_library(badet_dev_flags INTERFACE)
target_compile_options(badet_dev_flags INTERFACE
  $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion>
  $<$<AND:$<BOOL:${BADET_WARNINGS_AS_ERRORS}>,$<CXX_COMPILER_ID:GNU,Clang>>:-Werror>)
if(BADET_SANITIZE)
  # UBSan's alignment, null, vptr, object-size and pointer-overflow checks are left out: at -O1 they
  # double GCC's compile time (kitti_track.cpp: 64 s with the checks below, 132 s with all of
  # -fsanitize=undefined), and ASan already reports null dereferences and out-of-object accesses.
  set(BADET_SANITIZERS address,signed-integer-overflow,shift,integer-divide-by-zero,unreachable,vla-bound,float-cast-overflow,bounds,bool,enum,return,builtin)
  target_compile_options(badet_dev_flags INTERFACE
    -fsanitize=${BADET_SANITIZERS} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  target_link_options(badet_dev_flags INTERFACE -fsanitize=${BADET_SANITIZERS})
endif()

# Fixtures of badet's own tests, benchmarks, examples and fuzzers (the NIST StRD models, synthetic
# OBA tracklets): headers in tests/, never installed, not part of the library.
add_library(badet_fixtures INTERFACE)
target_include_directories(badet_fixtures INTERFACE ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(badet_fixtures INTERFACE badet)

if(BADET_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(BADET_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
if(BADET_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(BADET_BUILD_PYTHON)
  add_subdirectory(python)
endif()
if(BADET_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()

if(BADET_INSTALL)
  install(DIRECTORY include/badet TYPE INCLUDE)
  set(BADET_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/cmake/badet)
  install(TARGETS badet EXPORT badetTargets)
  install(EXPORT badetTargets NAMESPACE badet:: DESTINATION ${BADET_CMAKE_DIR})
  # Each backend in its own export set, loaded by the config file only when asked for.
  foreach(backend IN ITEMS ceres nlopt torch)
    if(TARGET badet_${backend})
      install(TARGETS badet_${backend} EXPORT badet-${backend}-targets)
      install(EXPORT badet-${backend}-targets NAMESPACE badet:: DESTINATION ${BADET_CMAKE_DIR})
    endif()
  endforeach()
  configure_package_config_file(cmake/badetConfig.cmake.in
    ${PROJECT_BINARY_DIR}/badetConfig.cmake INSTALL_DESTINATION ${BADET_CMAKE_DIR})
  write_basic_package_version_file(${PROJECT_BINARY_DIR}/badetConfigVersion.cmake
    COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
  install(FILES ${PROJECT_BINARY_DIR}/badetConfig.cmake ${PROJECT_BINARY_DIR}/badetConfigVersion.cmake
    DESTINATION ${BADET_CMAKE_DIR})
endif()
