# ViSP 3.5 peer for bench/bench_calibration_auto.py: vpMbGenericTracker with moving edges only
# (EDGE_TRACKER), stereo, started from the design data's pose (visp_edges).
cmake_minimum_required(VERSION 3.16)
project(teletwin_visp_edges CXX)
set(CMAKE_CXX_STANDARD 17)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_package(VISP REQUIRED visp_core visp_mbt visp_io visp_me)
add_executable(visp_edges visp_edges.cpp)
target_include_directories(visp_edges PRIVATE ${VISP_INCLUDE_DIRS})
target_link_libraries(visp_edges PRIVATE ${VISP_LIBRARIES})
