# CMake build of the generated LMPC package (scenario "@SCENARIO@").
#   cmake -S . -B build && cmake --build build && ./build/example_main > trajectory.csv
# DAQP @DAQP_VERSION@ is compiled in from its sources (daqp/src, MIT licence in daqp/LICENSE):
# a toolchain file for the target is all a cross build needs.
cmake_minimum_required(VERSION 3.10)
project(lmpc C)
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)  # -std=c99, not gnu99: no fused multiply-adds (same bits as Python)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
# -DLMPC_NATIVE=ON: -march=native, tuned for the build machine (opt-in)
option(LMPC_NATIVE "compile with -march=native" OFF)
if(LMPC_NATIVE)
  add_compile_options(-march=native)
endif()

set(DAQP_SOURCES @DAQP_SOURCES@)
add_library(lmpc STATIC lmpc.c lmpc_daqp.c lmpc_casadi.c ${DAQP_SOURCES})
target_include_directories(lmpc PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
                                       ${CMAKE_CURRENT_SOURCE_DIR}/daqp/include)
target_compile_options(lmpc PRIVATE -Wall -Wextra -Werror)
# CasADi's generated file declares helpers and arguments it does not use.
set_source_files_properties(lmpc_casadi.c PROPERTIES COMPILE_OPTIONS
                            "@CASADI_WARNING_FLAGS_CMAKE@")
# DAQP built without PROFILING leaves a timing argument unused.
set_source_files_properties(${DAQP_SOURCES} PROPERTIES COMPILE_OPTIONS "@DAQP_WARNING_FLAGS@"
                            INCLUDE_DIRECTORIES ${CMAKE_CURRENT_SOURCE_DIR}/daqp/include/daqp)
target_link_libraries(lmpc PUBLIC m)

add_executable(example_main example_main.c)
target_compile_options(example_main PRIVATE -Wall -Wextra -Werror)
target_link_libraries(example_main PRIVATE lmpc)
