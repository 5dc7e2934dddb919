# Optional dependencies, used by examples, tools and the opt-in headers only (DESIGN 1).
# Each sets DIAL_HAVE_<NAME> and, where found, an imported target that dial's own targets can link.
find_package(benchmark QUIET)
set(DIAL_HAVE_BENCHMARK ${benchmark_FOUND})

find_package(CLI11 QUIET CONFIG)
set(DIAL_HAVE_CLI11 ${CLI11_FOUND})

enable_language(C)  # FindHDF5 compiles a C probe
find_package(HDF5 QUIET COMPONENTS C)
set(DIAL_HAVE_HDF5 ${HDF5_FOUND})
if(HDF5_FOUND AND NOT TARGET dial_hdf5)
  add_library(dial_hdf5 INTERFACE)
  target_include_directories(dial_hdf5 SYSTEM INTERFACE ${HDF5_INCLUDE_DIRS})
  target_link_libraries(dial_hdf5 INTERFACE ${HDF5_LIBRARIES})
  target_compile_definitions(dial_hdf5 INTERFACE DIAL_HAVE_HDF5=1 ${HDF5_DEFINITIONS})
endif()

find_path(DIAL_STB_INCLUDE_DIR stb_image_write.h PATH_SUFFIXES stb)
if(DIAL_STB_INCLUDE_DIR AND NOT TARGET dial_stb)
  set(DIAL_HAVE_STB ON)
  add_library(dial_stb INTERFACE)
  target_include_directories(dial_stb SYSTEM INTERFACE ${DIAL_STB_INCLUDE_DIR})
  # Debian's libstb-dev ships the implementations compiled in libstb; link it when present.
  find_library(DIAL_STB_LIBRARY stb)
  if(DIAL_STB_LIBRARY)
    target_link_libraries(dial_stb INTERFACE ${DIAL_STB_LIBRARY})
    target_compile_definitions(dial_stb INTERFACE DIAL_STB_LINKED=1)
  endif()
  target_compile_definitions(dial_stb INTERFACE DIAL_HAVE_STB=1)
else()
  set(DIAL_HAVE_STB OFF)
endif()

# MuJoCo (PointGoal). Its CMake config needs libqhull-dev and OpenGL development files on Debian 12 (DESIGN 6).
find_package(mujoco 2.2 QUIET)
option(DIAL_WITH_MUJOCO "Build the MuJoCo environments (PointGoal)" ${mujoco_FOUND})
if(DIAL_WITH_MUJOCO)
  if(NOT mujoco_FOUND)
    message(FATAL_ERROR "DIAL_WITH_MUJOCO is ON but MuJoCo was not found (apt-get install libmujoco-dev libqhull-dev libgl-dev)")
  endif()
  if(NOT TARGET dial_mujoco)
    add_library(dial_mujoco INTERFACE)
    target_link_libraries(dial_mujoco INTERFACE mujoco::mujoco)
    target_compile_definitions(dial_mujoco INTERFACE DIAL_HAVE_MUJOCO=1)
  endif()
  set(DIAL_HAVE_MUJOCO ON)
else()
  set(DIAL_HAVE_MUJOCO OFF)
endif()

message(STATUS "dial optional dependencies: benchmark=${DIAL_HAVE_BENCHMARK} CLI11=${DIAL_HAVE_CLI11} "
               "HDF5=${DIAL_HAVE_HDF5} stb=${DIAL_HAVE_STB} MuJoCo=${DIAL_HAVE_MUJOCO}")
