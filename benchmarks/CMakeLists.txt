find_package(benchmark REQUIRED)

function(badet_add_benchmark name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE badet::badet benchmark::benchmark badet_dev_flags ${ARGN})
endfunction()

badet_add_benchmark(bench_iou)
# The SE3 benchmark runs Ceres's rotation.h and Eigen's geometry module beside badet's Lie groups.
if(TARGET badet::ceres)
  badet_add_benchmark(bench_se3 badet::ceres)
else()
  message(STATUS "badet: bench_se3 skipped (needs Ceres as the peer)")
endif()
