find_package(benchmark REQUIRED)

# Off by default: the benchmarks measure the instruction set CMake's flags give. On, they are
# compiled for this machine's (AVX2, FMA, ...), as a user of the header-only library may compile
# it; the Ceres and NLopt peers' prebuilt libraries keep Debian's baseline, their templates
# (Ceres's autodiff) compiled here do not.
option(BADET_BENCH_NATIVE_ARCH "Compile the benchmarks with -march=native" OFF)

# One executable per benchmarks/bench_*.cpp. A name containing "_ceres" or "_nlopt" links that
# backend (the peer measured in the same run) and is skipped when it is not available.
file(GLOB badet_bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(src IN LISTS badet_bench_sources)
  get_filename_component(name ${src} NAME_WE)
  badet_backends_of(${name} extra available)
  if(available)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE badet::badet badet_fixtures benchmark::benchmark badet_dev_flags ${extra})
    if(BADET_BENCH_NATIVE_ARCH)
      # GCC 12 warns about its own AVX-512 intrinsics inlined into Eigen's kernels.
      target_compile_options(${name} PRIVATE -march=native $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
    endif()
  else()
    message(STATUS "badet: ${name} skipped (needs ${extra})")
  endif()
endforeach()
