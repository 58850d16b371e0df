# The private extension badet._core. Built by scikit-build-core for `pip install .`, and in a
# plain CMake build into <build>/python/badet so that ctest can run pytest on it in place.
find_package(Python 3.9 COMPONENTS Interpreter Development.Module)
if(Python_FOUND AND NOT pybind11_DIR)
  execute_process(COMMAND ${Python_EXECUTABLE} -m pybind11 --cmakedir
                  OUTPUT_VARIABLE _badet_pybind11_dir OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(_badet_pybind11_dir)
    set(pybind11_DIR ${_badet_pybind11_dir})
  endif()
endif()
find_package(pybind11 2.10 CONFIG QUIET)
if(NOT Python_FOUND OR NOT pybind11_FOUND)
  if(SKBUILD)
    message(FATAL_ERROR "badet: the Python module needs Python development files and pybind11")
  endif()
  message(STATUS "badet: Python module skipped (Python development files or pybind11 not found)")
  return()
endif()

# Every python/src/*.cpp is part of the one extension module.
file(GLOB badet_binding_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
pybind11_add_module(_core MODULE ${badet_binding_sources})
target_link_libraries(_core PRIVATE badet::badet badet_dev_flags)
# badet.batch runs the reference detector of examples/ (a header) on simulated sequences.
target_include_directories(_core PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../examples/reference_detector)

if(SKBUILD)
  install(TARGETS _core LIBRARY DESTINATION badet)
else()
  set(_badet_pkg ${CMAKE_CURRENT_BINARY_DIR}/badet)
  set_target_properties(_core PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${_badet_pkg})
  file(GLOB _badet_py_files CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/badet/*)
  foreach(f IN LISTS _badet_py_files)
    get_filename_component(name ${f} NAME)
    configure_file(${f} ${_badet_pkg}/${name} COPYONLY)
  endforeach()
  if(BADET_BUILD_TESTS)
    add_test(NAME pytest COMMAND ${Python_EXECUTABLE} -m pytest -q ${CMAKE_CURRENT_SOURCE_DIR}/tests
             WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
    set_tests_properties(pytest PROPERTIES ENVIRONMENT "PYTHONPATH=${CMAKE_CURRENT_BINARY_DIR}")
  endif()
endif()
