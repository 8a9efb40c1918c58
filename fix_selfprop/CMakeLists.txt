# Builds selfpropplugin.so, the LAMMPS plugin of selfprop (fix selfprop, fix selfprop/walls,
# fix gear3, compute selfprop/contacts), against the headers of a LAMMPS source tree of your
# own, the way LAMMPS's examples/plugins builds its plugins: the plugin needs the headers
# only, and LAMMPS's symbols resolve when the lmp that loads it starts. docs/plugin-build.md
# gives the steps; in short:
#
#   cmake -S fix_selfprop -B build-plugin -D LAMMPS_SOURCE_DIR=$HOME/lammps/src
#   cmake --build build-plugin
#   export LAMMPS_PLUGIN_PATH=$PWD/build-plugin      # lmp loads every *plugin.so found there
#
# The plugin must be built for the same LAMMPS version, integer sizes (LAMMPS_SIZES) and MPI
# as the lmp that loads it: a mismatch shows as "undefined symbol" when it is loaded.

cmake_minimum_required(VERSION 3.16)
project(selfpropplugin LANGUAGES CXX)

if(CMAKE_SOURCE_DIR STREQUAL CMAKE_BINARY_DIR)
  message(FATAL_ERROR "build the plugin in a folder of its own: cmake -S fix_selfprop -B build-plugin ...")
endif()
if(CMAKE_SYSTEM_NAME STREQUAL Windows)
  message(FATAL_ERROR "LAMMPS loads plugins on Linux and macOS only")
endif()

set(LAMMPS_SOURCE_DIR "" CACHE PATH "the src/ folder of the LAMMPS source tree the plugin is built for")
set(LAMMPS_HEADER_DIR "${LAMMPS_SOURCE_DIR}" CACHE PATH "where lammps.h and the other LAMMPS headers are")
if(NOT EXISTS "${LAMMPS_HEADER_DIR}/lammps.h")
  message(FATAL_ERROR "no lammps.h in LAMMPS_HEADER_DIR='${LAMMPS_HEADER_DIR}': give -D LAMMPS_SOURCE_DIR=PATH/lammps/src "
                      "(or -D LAMMPS_HEADER_DIR= the folder of an installed LAMMPS's headers)")
endif()
# the LAMMPS headers the plugin's sources include (neigh_request.h where the tree has it: fix_selfprop.cpp)
foreach(header atom.h comm.h compute.h domain.h error.h fix.h force.h memory.h neigh_list.h
        neighbor.h pair.h update.h utils.h)
  if(NOT EXISTS "${LAMMPS_HEADER_DIR}/${header}")
    message(FATAL_ERROR "LAMMPS_HEADER_DIR='${LAMMPS_HEADER_DIR}' has lammps.h but no ${header}: is it a LAMMPS tree?")
  endif()
endforeach()

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

# LAMMPS's integer sizes change the layout of its classes: take those of the LAMMPS you load into
set(LAMMPS_SIZES "smallbig" CACHE STRING "the LAMMPS_SIZES the lmp was built with: smallbig, bigbig or smallsmall")
set_property(CACHE LAMMPS_SIZES PROPERTY STRINGS smallbig bigbig smallsmall)
if(NOT LAMMPS_SIZES MATCHES "^(smallbig|bigbig|smallsmall)$")
  message(FATAL_ERROR "LAMMPS_SIZES='${LAMMPS_SIZES}' is none of smallbig, bigbig, smallsmall")
endif()
string(TOUPPER "${LAMMPS_SIZES}" sizes)

# an MPI lmp needs the plugin compiled with the same MPI's mpi.h; a serial lmp uses LAMMPS's stubs
option(BUILD_MPI "build for an MPI lmp (OFF: a serial lmp, LAMMPS's src/STUBS)" ON)

add_library(selfpropplugin MODULE
  selfpropplugin.cpp
  fix_selfprop.cpp
  fix_selfprop_walls.cpp
  fix_gear3.cpp
  compute_selfprop_contacts.cpp)
target_include_directories(selfpropplugin PRIVATE "${LAMMPS_HEADER_DIR}")
target_compile_definitions(selfpropplugin PRIVATE "LAMMPS_${sizes}")
if(BUILD_MPI)
  set(MPI_CXX_SKIP_MPICXX TRUE)  # LAMMPS uses the C API only
  find_package(MPI REQUIRED COMPONENTS CXX)
  target_link_libraries(selfpropplugin PRIVATE MPI::MPI_CXX)
else()
  if(NOT EXISTS "${LAMMPS_SOURCE_DIR}/STUBS/mpi.h")
    message(FATAL_ERROR "BUILD_MPI=OFF needs LAMMPS's serial stubs, LAMMPS_SOURCE_DIR/STUBS/mpi.h")
  endif()
  target_include_directories(selfpropplugin PRIVATE "${LAMMPS_SOURCE_DIR}/STUBS")
endif()
# LAMMPS auto-loads only files named *plugin.so; its symbols stay undefined until then
set_target_properties(selfpropplugin PROPERTIES PREFIX "" SUFFIX ".so")
if(CMAKE_SYSTEM_NAME STREQUAL Darwin)
  target_link_options(selfpropplugin PRIVATE "LINKER:-undefined,dynamic_lookup")
endif()

include(GNUInstallDirs)
install(TARGETS selfpropplugin LIBRARY DESTINATION "${CMAKE_INSTALL_LIBDIR}/lammps/plugins")
