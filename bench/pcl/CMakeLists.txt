# PCL 1.13 peers for bench/bench_perception.py: RadiusOutlierRemoval + SACSegmentation sphere
# (pcl_sphere), normals by KdTree and integral images (pcl_normals), and the cylinder-segmentation
# tutorial pipeline (pcl_cylinder) and its cylinder stage taken apart (pcl_cylinder_stages).
# PCL's own PCLConfig.cmake drags in VTK (and, through it, MPI) that this harness never uses and
# that Debian's libpcl-dev does not always bring, so the few libraries are found directly.
cmake_minimum_required(VERSION 3.16)
project(teletwin_pcl_sphere CXX)
set(CMAKE_CXX_STANDARD 17)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_path(PCL_INCLUDE pcl/point_types.h PATH_SUFFIXES pcl-1.13 REQUIRED)
find_path(EIGEN_INCLUDE Eigen/Core PATH_SUFFIXES eigen3 REQUIRED)
set(libs)
foreach(name pcl_common pcl_io pcl_io_ply pcl_filters pcl_sample_consensus pcl_segmentation
        pcl_search pcl_kdtree pcl_octree pcl_features)
  find_library(lib_${name} ${name} REQUIRED)
  list(APPEND libs ${lib_${name}})
endforeach()
find_package(Boost REQUIRED COMPONENTS filesystem)
foreach(peer pcl_sphere pcl_normals pcl_cylinder pcl_cylinder_stages)
  add_executable(${peer} ${peer}.cpp)
  target_include_directories(${peer} PRIVATE ${PCL_INCLUDE} ${EIGEN_INCLUDE})
  target_link_libraries(${peer} PRIVATE ${libs} Boost::filesystem)
endforeach()
