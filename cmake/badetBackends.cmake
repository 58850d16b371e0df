# badet_backends_of(<name> <libs_var> <available_var>): the opt-in backends a program of badet's
# own needs, read from its name (one containing "_ceres", "_nlopt" or "_torch" links that backend), and
# whether they are all built here. Used by tests/, benchmarks/ and examples/ alike.
function(badet_backends_of name libs_var available_var)
  set(libs "")
  set(available TRUE)
  foreach(backend IN ITEMS ceres nlopt torch)
    if(name MATCHES "_${backend}")
      list(APPEND libs badet::${backend})
      if(NOT TARGET badet::${backend})
        set(available FALSE)
      endif()
    endif()
  endforeach()
  set(${libs_var} "${libs}" PARENT_SCOPE)
  set(${available_var} ${available} PARENT_SCOPE)
endfunction()
