# Every third-party dependency, found once. All come from Debian packages (scripts/install-deps.sh).
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(PkgConfig REQUIRED)
pkg_check_modules(CLP REQUIRED IMPORTED_TARGET clp)
# glTF export (src/io/gltf.cpp). Debian builds tinygltf as a shared library (see its README.Debian), so no
# TINYGLTF_IMPLEMENTATION and no stb / nlohmann-json include paths are needed here.
find_package(TinyGLTF REQUIRED)
# Scene files other than glTF: FBX, Collada, DirectX, ... (src/io/assimp_reader.cpp).
find_package(assimp 5.2 REQUIRED)
# The .hsk file (src/io/hsk.cpp): zstd compresses its sections, zlib's CRC-32 checks it.
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
find_package(ZLIB REQUIRED)
# report.json (src/io/report.cpp).
find_package(nlohmann_json 3.10 REQUIRED)
if(HYPERSKIN_BUILD_APP OR HYPERSKIN_BUILD_TESTS OR HYPERSKIN_BUILD_BENCH)
  find_package(CLI11 REQUIRED)
endif()
if(HYPERSKIN_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
