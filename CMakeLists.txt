cmake_minimum_required(VERSION 3.25)
project(hyperskin VERSION 0.2.0 LANGUAGES CXX)

# Tests and the benchmark only when hyperskin is the project being built, not when another project includes it.
option(HYPERSKIN_BUILD_APP "Build the hyperskin command-line tool" ON)
option(HYPERSKIN_BUILD_TESTS "Build the GoogleTest suite" ${PROJECT_IS_TOP_LEVEL})
option(HYPERSKIN_BUILD_BENCH "Build the benchmark program (build/bench/hyperskin_bench)" ${PROJECT_IS_TOP_LEVEL})
option(HYPERSKIN_BUILD_PYTHON "Build the Python module (needs pybind11-dev, python3-dev)" ON)
option(HYPERSKIN_NATIVE "Optimise hyperskin's own code for the building machine's CPU (-march=native); see README" OFF)
option(HYPERSKIN_SANITIZE "Build everything (library, CLI, tests) with AddressSanitizer and UBSan" OFF)
option(HYPERSKIN_REPORT_VIEWER "Build the HTML report's viewer into the io library (needs node and npm ci in tools/report)" ON)
option(HYPERSKIN_FUZZ "Build the libFuzzer targets in fuzz/ (clang only; implies HYPERSKIN_SANITIZE)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# The libraries are static by default (BUILD_SHARED_LIBS=ON makes them shared); position-independent either way, so
# that the Python module can link them.
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

include(GNUInstallDirs)
include(cmake/dependencies.cmake)

# Warnings, applied PRIVATE to our own targets only.
set(HYPERSKIN_WARNINGS -Wall -Wextra -Wpedantic -Wno-unknown-pragmas)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # GCC 12 reports false positives: "may be used uninitialized" inside Eigen's AVX-512 kernels (-march=native) and
  # -Wrestrict inside std::string concatenation (GCC bug 105329).
  list(APPEND HYPERSKIN_WARNINGS -Wno-maybe-uninitialized -Wno-restrict)
endif()

# -march=native (opt-in) applies PRIVATE to each of our own targets, through this function. Eigen's memory alignment
# depends on the instruction set and is part of its ABI (who allocates with what alignment, and who frees): so with
# HYPERSKIN_NATIVE, hyperskin::core pins it PUBLIC (below) to the same value for every translation unit that uses
# it, whatever flags that unit is compiled with. Without HYPERSKIN_NATIVE, Eigen keeps its defaults.
function(hyperskin_cpu_flags target)
  if(HYPERSKIN_NATIVE)
    target_compile_options(${target} PRIVATE -march=native)
  endif()
endfunction()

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

# hyperskin/version.h: the version, for the CLI's --version and for users of the package.
configure_file(cmake/version.h.in ${PROJECT_BINARY_DIR}/include/hyperskin/version.h @ONLY)

# ---- hyperskin::core: the method. Eigen + OpenMP (+ Clp for the simplex LPs); no I/O, no printing.
add_library(hyperskin_core
  src/options.cpp
  src/vertex_transforms.cpp
  src/closest_flat.cpp
  src/simplex.cpp
  src/refine.cpp
  src/fit.cpp
  src/partial_fit.cpp
  src/skeleton.cpp
  src/skinning.cpp
  src/metrics.cpp
  src/synthetic.cpp
  src/quantize.cpp
  src/detail/animation_checks.cpp
  src/detail/flat_newton.cpp
  src/detail/flat_solver.cpp
  src/detail/flat_start.cpp
  src/detail/lbfgs.cpp
  src/detail/levenberg_marquardt.cpp
  src/detail/anderson.cpp
  src/detail/row_lp.cpp
  src/detail/dense_lp.cpp
  src/detail/clp_row_lp.cpp
  src/detail/joint_polish.cpp
  src/detail/refiner.cpp
  src/detail/rig_newton.cpp
  src/detail/simplex_qp.cpp
  src/detail/mesh_graph.cpp
  src/detail/rigid_clustering.cpp
  src/detail/skinning_systems.cpp
)
add_library(hyperskin::core ALIAS hyperskin_core)
set_target_properties(hyperskin_core PROPERTIES EXPORT_NAME core OUTPUT_NAME hyperskin_core)
target_include_directories(hyperskin_core
  PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include> $<BUILD_INTERFACE:${PROJECT_BINARY_DIR}/include>
         $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE src)
target_compile_features(hyperskin_core PUBLIC cxx_std_20)
target_link_libraries(hyperskin_core PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX PRIVATE PkgConfig::CLP)
target_compile_options(hyperskin_core PRIVATE ${HYPERSKIN_WARNINGS})
hyperskin_cpu_flags(hyperskin_core)
# Eigen must not start threads of its own: our loops are parallel over fixed blocks, which keeps results identical
# for any thread count.
target_compile_definitions(hyperskin_core PUBLIC EIGEN_DONT_PARALLELIZE)
if(HYPERSKIN_NATIVE)
  # See hyperskin_cpu_flags: 64 bytes is the most any instruction set asks for (AVX-512).
  target_compile_definitions(hyperskin_core PUBLIC EIGEN_MAX_ALIGN_BYTES=64 EIGEN_MAX_STATIC_ALIGN_BYTES=64)
endif()

# ---- The HTML report's viewer (tools/report): its script (three.js and src/viewer.js, bundled by esbuild) and page
# template, generated into a C++ source file that the io library compiles in, so that the CLI needs no files at run
# time and the report no network.
if(HYPERSKIN_REPORT_VIEWER)
  find_program(HYPERSKIN_NODE node)
  set(report_dir ${PROJECT_SOURCE_DIR}/tools/report)
  if(NOT HYPERSKIN_NODE OR NOT EXISTS ${report_dir}/node_modules/three/package.json
     OR NOT EXISTS ${report_dir}/node_modules/esbuild/package.json)
    message(FATAL_ERROR "The HTML report's viewer needs node and tools/report/node_modules: run "
                        "scripts/install-deps.sh (it runs npm ci there), or configure with -DHYPERSKIN_REPORT_VIEWER=OFF "
                        "(then `hyperskin report` and `fit --report` say that this build has no viewer).")
  endif()
  set(HYPERSKIN_REPORT_VIEWER_SOURCE ${CMAKE_CURRENT_BINARY_DIR}/generated/report_viewer.cpp)
  add_custom_command(OUTPUT ${HYPERSKIN_REPORT_VIEWER_SOURCE}
    COMMAND ${HYPERSKIN_NODE} ${report_dir}/build.mjs ${HYPERSKIN_REPORT_VIEWER_SOURCE}
    DEPENDS ${report_dir}/build.mjs ${report_dir}/src/viewer.js ${report_dir}/src/page.html
            ${report_dir}/package-lock.json
    COMMENT "Bundling the HTML report's viewer (tools/report)" VERBATIM)
else()
  set(HYPERSKIN_REPORT_VIEWER_SOURCE src/io/detail/no_report_viewer.cpp)
endif()

# ---- hyperskin::io: file formats (OBJ, npy, DMAT, Tmat, skin.txt, PC2, MDD, glTF, and the scene formats of Assimp)
# and the rig directory.
add_library(hyperskin_io
  src/io/obj.cpp
  src/io/npy.cpp
  src/io/dmat.cpp
  src/io/skin_txt.cpp
  src/io/gltf.cpp
  src/io/gltf_reader.cpp
  src/io/assimp_reader.cpp
  src/io/scene.cpp
  src/io/point_cache.cpp
  src/io/animation.cpp
  src/io/detail/scene_frames.cpp
  src/io/rig.cpp
  src/io/report.cpp
  src/io/html_report.cpp
  src/io/hsk.cpp
  src/io/compress.cpp
  ${HYPERSKIN_REPORT_VIEWER_SOURCE}
  src/io/staging.cpp
  src/io/detail/text_file.cpp
)
add_library(hyperskin::io ALIAS hyperskin_io)
set_target_properties(hyperskin_io PROPERTIES EXPORT_NAME io OUTPUT_NAME hyperskin_io)
target_link_libraries(hyperskin_io PUBLIC hyperskin_core
  PRIVATE TinyGLTF::TinyGLTF nlohmann_json::nlohmann_json assimp::assimp PkgConfig::ZSTD ZLIB::ZLIB)
target_compile_options(hyperskin_io PRIVATE ${HYPERSKIN_WARNINGS})
hyperskin_cpu_flags(hyperskin_io)

if(HYPERSKIN_BUILD_APP)
  add_executable(hyperskin
    app/main.cpp
    app/cli_options.cpp
    app/progress_printer.cpp
    app/command_util.cpp
    app/fit_command.cpp
    app/eval_command.cpp
    app/example_command.cpp
    app/convert_command.cpp
    app/report_command.cpp
    app/compress_command.cpp
    app/malloc_tunables.cpp
  )
  target_link_libraries(hyperskin PRIVATE hyperskin_core hyperskin_io CLI11::CLI11)
  target_compile_options(hyperskin PRIVATE ${HYPERSKIN_WARNINGS})
  hyperskin_cpu_flags(hyperskin)
  # The binary lives at build/hyperskin.
  set_target_properties(hyperskin PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
endif()

# ---- The Python module (python/): for Debian's own Python, not another python3 that PATH may find first.
if(HYPERSKIN_BUILD_TESTS)
  enable_testing()  # before python/, whose pytest is a test too
endif()
if(HYPERSKIN_BUILD_PYTHON)
  if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python_EXECUTABLE /usr/bin/python3)
  endif()
  add_subdirectory(python)
endif()

# ---- Installation: headers, libraries, the CLI and a CMake package (find_package(hyperskin CONFIG)).
include(CMakePackageConfigHelpers)
install(TARGETS hyperskin_core hyperskin_io EXPORT hyperskinTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/hyperskin DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES ${PROJECT_BINARY_DIR}/include/hyperskin/version.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/hyperskin)
if(HYPERSKIN_BUILD_APP)
  install(TARGETS hyperskin RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
set(HYPERSKIN_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/hyperskin)
install(EXPORT hyperskinTargets NAMESPACE hyperskin:: DESTINATION ${HYPERSKIN_CMAKE_DIR})
configure_package_config_file(cmake/hyperskinConfig.cmake.in ${PROJECT_BINARY_DIR}/hyperskinConfig.cmake
  INSTALL_DESTINATION ${HYPERSKIN_CMAKE_DIR})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/hyperskinConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/hyperskinConfig.cmake ${PROJECT_BINARY_DIR}/hyperskinConfigVersion.cmake
  DESTINATION ${HYPERSKIN_CMAKE_DIR})

# Where the shared datasets are, if they exist (tests skip their cases when not).
# -DHYPERSKIN_DATA_DIR=... points elsewhere (scripts/fuzz.sh points it at nothing: under ASan those tests take minutes).
if(NOT DEFINED HYPERSKIN_DATA_DIR)
  get_filename_component(HYPERSKIN_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" ABSOLUTE)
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
