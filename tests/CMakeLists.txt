include(GoogleTest)

# One test executable per module, mirroring src/.
function(hyperskin_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE hyperskin_core hyperskin_io GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE HYPERSKIN_DATA_DIR="${HYPERSKIN_DATA_DIR}")
  if(TARGET hyperskin)
    target_compile_definitions(${name} PRIVATE HYPERSKIN_CLI="$<TARGET_FILE:hyperskin>")
  endif()
  target_compile_options(${name} PRIVATE ${HYPERSKIN_WARNINGS})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

foreach(t obj_test npy_test dmat_test skin_txt_test fit_test simplex_test closest_flat_test vertex_transforms_test metrics_test refine_test cli_test
    cli_input_test)
  hyperskin_test(${t})
endforeach()

# Step 2's test also checks the global step's normal equations, an internal header.
target_include_directories(closest_flat_test PRIVATE ${CMAKE_SOURCE_DIR}/src)

# glTF export: reads the files back with tinygltf, and runs the Khronos validator (tools/gltf-validate, installed by
# scripts/install-deps.sh) with node; that case skips itself when node or the validator is missing.
find_program(HYPERSKIN_NODE node)
hyperskin_test(gltf_test)
target_link_libraries(gltf_test PRIVATE TinyGLTF::TinyGLTF)
foreach(t gltf_test cli_test)
  target_compile_definitions(${t} PRIVATE HYPERSKIN_NODE="${HYPERSKIN_NODE}"
    HYPERSKIN_GLTF_VALIDATOR="${CMAKE_SOURCE_DIR}/tools/gltf-validate/validate.mjs")
endforeach()
