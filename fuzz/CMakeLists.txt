# libFuzzer targets (HYPERSKIN_FUZZ=ON, clang only): one per file-format reader, and one for the whole fit on tiny
# animations. The top-level CMakeLists.txt already compiles every target with ASan + UBSan (HYPERSKIN_FUZZ implies
# HYPERSKIN_SANITIZE). scripts/fuzz.sh builds and runs them over the seed corpora in fuzz/corpus/<target>/.

# Coverage feedback from the libraries, which is where the parsing and the fit happen (PRIVATE: the tests and the CLI
# that link them need none, and compile faster without it).
target_compile_options(hyperskin_core PRIVATE -fsanitize=fuzzer-no-link)
target_compile_options(hyperskin_io PRIVATE -fsanitize=fuzzer-no-link)

foreach(target fuzz_obj fuzz_npy fuzz_dmat fuzz_skin_txt fuzz_rig fuzz_point_cache fuzz_gltf_scene fuzz_assimp_scene
    fuzz_fit fuzz_html_report fuzz_hsk)
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} PRIVATE hyperskin_core hyperskin_io)
  target_compile_options(${target} PRIVATE ${HYPERSKIN_WARNINGS} -fsanitize=fuzzer)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
endforeach()
target_link_libraries(fuzz_hsk PRIVATE ZLIB::ZLIB)  # fixes the checksum of mutated files
