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
  hyperskin_cpu_flags(${name})
  # CTest runs as many test processes as cores (-j), each with OpenMP's team of every core: spinning waits in the
  # many short parallel regions of small fits then cost 10–20× (ExactRig.RigidFitsOfACharacterWithABoneThatMovesInFew
  # Poses: 1.5 s alone, 43 s beside another test, 2.0 s there with passive waits).
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "OMP_WAIT_POLICY=PASSIVE")
endfunction()

foreach(t options_test obj_test npy_test dmat_test skin_txt_test rig_io_test scene_test fit_test simplex_test
    closest_flat_test vertex_transforms_test metrics_test refine_test cli_test cli_input_test html_report_test
    quantize_test hsk_test compress_test partial_fit_test skeleton_test rigid_clustering_test)
  hyperskin_test(${t})
endforeach()

# Debian's Blender makes the scene tests' input files with its own exporters, and plays back our glTF exports; the
# tests that need it skip themselves when it is missing (scripts/install-deps.sh installs it).
find_program(HYPERSKIN_BLENDER blender)
if(NOT HYPERSKIN_BLENDER)
  set(HYPERSKIN_BLENDER "")
endif()
# The CLI's own helpers that its tests call directly.
target_sources(cli_test PRIVATE ${PROJECT_SOURCE_DIR}/app/malloc_tunables.cpp)
target_include_directories(cli_test PRIVATE ${PROJECT_SOURCE_DIR}/app)

foreach(t scene_test cli_test)
  target_compile_definitions(${t} PRIVATE HYPERSKIN_BLENDER="${HYPERSKIN_BLENDER}"
    HYPERSKIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endforeach()
target_link_libraries(scene_test PRIVATE TinyGLTF::TinyGLTF)

# Tests that check internal pieces (src/detail): Step 2's normal equations, Step 3's two row-LP solvers, the rigid
# clustering's bounds.
target_include_directories(closest_flat_test PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_include_directories(simplex_test PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_include_directories(refine_test PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_include_directories(rigid_clustering_test PRIVATE ${PROJECT_SOURCE_DIR}/src)
# report.json and the HTML report's data are parsed back.
target_link_libraries(rig_io_test PRIVATE nlohmann_json::nlohmann_json)
target_link_libraries(html_report_test PRIVATE nlohmann_json::nlohmann_json)
# The .hsk tests make checksums right again, to reach the checks behind them.
target_link_libraries(hsk_test PRIVATE ZLIB::ZLIB)
target_compile_definitions(hsk_test PRIVATE HYPERSKIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# glTF export: reads the files back with tinygltf, and runs the Khronos validator (tools/gltf-validate, installed by
# scripts/install-deps.sh) with node; that case skips itself when node or the validator is missing.
find_program(HYPERSKIN_NODE node)
hyperskin_test(gltf_test)
target_link_libraries(gltf_test PRIVATE TinyGLTF::TinyGLTF)
foreach(t gltf_test cli_test)
  target_compile_definitions(${t} PRIVATE HYPERSKIN_NODE="${HYPERSKIN_NODE}"
    HYPERSKIN_GLTF_VALIDATOR="${PROJECT_SOURCE_DIR}/tools/gltf-validate/validate.mjs")
endforeach()

# The HTML report in Debian's Chromium, headless, driven by playwright-core (tools/report, installed by
# scripts/install-deps.sh): it skips itself (exit 77) when Chromium is missing.
if(HYPERSKIN_REPORT_VIEWER AND TARGET hyperskin)
  add_test(NAME Report.ChromiumShowsTheRigAsHyperskinReconstructsIt
    COMMAND ${HYPERSKIN_NODE} ${PROJECT_SOURCE_DIR}/tools/report/test/report_test.mjs $<TARGET_FILE:hyperskin>
            ${CMAKE_CURRENT_BINARY_DIR}/report-work)
  set_tests_properties(Report.ChromiumShowsTheRigAsHyperskinReconstructsIt PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
endif()

# The installed package, used by a separate project (tests/consumer): cmake --install into a fresh prefix, then
# configure, build and run the consumer against it. Not in sanitized builds (the consumer would need the sanitizer
# runtimes too).
if(NOT HYPERSKIN_SANITIZE)
  add_test(NAME InstalledPackage.ConsumerProjectBuildsAndRuns
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.sh ${PROJECT_BINARY_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/consumer
            ${CMAKE_CURRENT_BINARY_DIR}/consumer-work)
  set_tests_properties(InstalledPackage.ConsumerProjectBuildsAndRuns PROPERTIES TIMEOUT 600)
endif()
