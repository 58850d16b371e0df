// A header on the geometry layer that includes the pipeline: cmake/check_layers.cmake must reject it
// (ctest layering_detects_violation).
#pragma once
#include "badet/pipeline/pipeline.hpp"
