cmake_minimum_required(VERSION 3.25)
project(hyperskin VERSION 0.1.0 LANGUAGES CXX)

option(HYPERSKIN_BUILD_APP "Build the hyperskin command-line tool" ON)
option(HYPERSKIN_BUILD_TESTS "Build the GoogleTest suite" ON)
option(HYPERSKIN_BUILD_BENCH "Build the benchmark program (build/bench/hyperskin_bench)" ON)
option(HYPERSKIN_NATIVE "Optimise for the building machine's CPU (-march=native)" ON)
option(HYPERSKIN_SANITIZE "Build everything (library, CLI, tests) with AddressSanitizer and UBSan" OFF)
option(HYPERSKIN_FUZZ "Build the libFuzzer targets in fuzz/ (clang only; implies HYPERSKIN_SANITIZE)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

include(cmake/dependencies.cmake)

# Warnings, applied PRIVATE to our own targets only.
set(HYPERSKIN_WARNINGS -Wall -Wextra -Wpedantic -Wno-unknown-pragmas)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # GCC 12 reports false positives: "may be used uninitialized" inside Eigen's AVX-512 kernels (-march=native) and
  # -Wrestrict inside std::string concatenation (GCC bug 105329).
  list(APPEND HYPERSKIN_WARNINGS -Wno-maybe-uninitialized)
endif()

# Sanitizers and fuzzing instrument every target, so they are set here, before any target is defined.
if(HYPERSKIN_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "HYPERSKIN_FUZZ needs clang (libFuzzer), e.g. -DCMAKE_CXX_COMPILER=clang++-14")
  endif()
  set(HYPERSKIN_SANITIZE ON)  # fuzz/CMakeLists.txt adds libFuzzer's coverage instrumentation to the libraries
endif()
if(HYPERSKIN_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# ---- hyperskin::core: the method. Eigen + OpenMP (+ Clp for the simplex LPs); no I/O, no printing.
add_library(hyperskin_core
  src/vertex_transforms.cpp
  src/closest_flat.cpp
  src/simplex.cpp
  src/skinning.cpp
  src/metrics.cpp
  src/fit.cpp
  src/refine.cpp
  src/synthetic.cpp
  src/detail/skinning_systems.cpp
)
add_library(hyperskin::core ALIAS hyperskin_core)
target_include_directories(hyperskin_core PUBLIC include PRIVATE src)
target_compile_features(hyperskin_core PUBLIC cxx_std_20)
target_link_libraries(hyperskin_core PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX PRIVATE PkgConfig::CLP)
target_compile_options(hyperskin_core PRIVATE ${HYPERSKIN_WARNINGS})
if(HYPERSKIN_NATIVE)
  # PUBLIC: every translation unit that uses Eigen must agree on the vector width (Eigen's alignment is part of its ABI).
  target_compile_options(hyperskin_core PUBLIC -march=native)
endif()
# Eigen must not start threads of its own: our loops are parallel over fixed blocks, which keeps results identical
# for any thread count.
target_compile_definitions(hyperskin_core PUBLIC EIGEN_DONT_PARALLELIZE)

# ---- hyperskin::io: file formats (OBJ, npy, DMAT, Tmat, skin.txt).
add_library(hyperskin_io
  src/io/obj.cpp
  src/io/npy.cpp
  src/io/dmat.cpp
  src/io/skin_txt.cpp
  src/io/gltf.cpp
  src/io/detail/text_file.cpp
)
add_library(hyperskin::io ALIAS hyperskin_io)
target_include_directories(hyperskin_io PUBLIC include)
target_link_libraries(hyperskin_io PUBLIC hyperskin_core PRIVATE TinyGLTF::TinyGLTF)
target_compile_options(hyperskin_io PRIVATE ${HYPERSKIN_WARNINGS})

if(HYPERSKIN_BUILD_APP)
  add_executable(hyperskin app/main.cpp app/commands.cpp)
  target_link_libraries(hyperskin PRIVATE hyperskin_core hyperskin_io CLI11::CLI11 nlohmann_json::nlohmann_json)
  target_compile_options(hyperskin PRIVATE ${HYPERSKIN_WARNINGS})
  target_compile_definitions(hyperskin PRIVATE HYPERSKIN_VERSION="${PROJECT_VERSION}")
  # The binary lives at build/hyperskin.
  set_target_properties(hyperskin PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
endif()

# Where the shared datasets are, if they exist (tests skip their cases when not).
# -DHYPERSKIN_DATA_DIR=... points elsewhere (scripts/fuzz.sh points it at nothing: under ASan those tests take minutes).
if(NOT DEFINED HYPERSKIN_DATA_DIR)
  get_filename_component(HYPERSKIN_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" ABSOLUTE)
endif()

if(HYPERSKIN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

if(HYPERSKIN_BUILD_BENCH)
  add_subdirectory(bench)
endif()

if(HYPERSKIN_FUZZ)
  add_subdirectory(fuzz)
endif()
