# The Python module (`import hyperskin`), for Debian's own /usr/bin/python3 (3.11), which is also the Python that
# Debian's Blender runs. It is built into build/python/hyperskin/ (PYTHONPATH=build/python), and `cmake --install`
# puts it in PREFIX/lib/python3.11/dist-packages, where Debian's Python looks (/usr/local: by default).
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 2.10 CONFIG REQUIRED)

set(HYPERSKIN_PYTHON_PACKAGE ${PROJECT_BINARY_DIR}/python/hyperskin)
# NO_EXTRAS: no link-time optimisation (GCC 12 prints false warnings through it), no stripping.
pybind11_add_module(hyperskin_python MODULE NO_EXTRAS hyperskin_module.cpp)
set_target_properties(hyperskin_python PROPERTIES CXX_VISIBILITY_PRESET hidden)
set_target_properties(hyperskin_python PROPERTIES OUTPUT_NAME _core LIBRARY_OUTPUT_DIRECTORY ${HYPERSKIN_PYTHON_PACKAGE})
target_link_libraries(hyperskin_python PRIVATE hyperskin_core hyperskin_io)
target_compile_options(hyperskin_python PRIVATE ${HYPERSKIN_WARNINGS})
hyperskin_cpu_flags(hyperskin_python)
# The package's Python side, and its type stub generated from the declarations (make_stub.py).
add_custom_command(TARGET hyperskin_python POST_BUILD
  COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/hyperskin/__init__.py ${HYPERSKIN_PYTHON_PACKAGE}/
  COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/make_stub.py ${HYPERSKIN_PYTHON_PACKAGE}
  COMMENT "hyperskin Python package in ${HYPERSKIN_PYTHON_PACKAGE}")

set(HYPERSKIN_PYTHON_INSTALL_DIR
    "${CMAKE_INSTALL_LIBDIR}/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/dist-packages"
    CACHE STRING "Where cmake --install puts the Python package, relative to the prefix")
install(DIRECTORY ${HYPERSKIN_PYTHON_PACKAGE} DESTINATION ${HYPERSKIN_PYTHON_INSTALL_DIR}
  PATTERN "__pycache__" EXCLUDE)

# pytest, from CTest, with Debian's Python and the package just built.
if(HYPERSKIN_BUILD_TESTS)
  set(HYPERSKIN_PYTEST_ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python" "HYPERSKIN_DATA_DIR=${HYPERSKIN_DATA_DIR}")
  if(TARGET hyperskin)
    list(APPEND HYPERSKIN_PYTEST_ENVIRONMENT "HYPERSKIN_CLI=$<TARGET_FILE:hyperskin>")
  endif()
  add_test(NAME Python.pytest COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests)
  set_tests_properties(Python.pytest PROPERTIES ENVIRONMENT "${HYPERSKIN_PYTEST_ENVIRONMENT}" TIMEOUT 900)
  # The Blender add-on (blender/), headless in Debian's Blender with this module on PYTHONPATH; then the README's
  # Blender example on the scene that test saves.
  find_program(HYPERSKIN_BLENDER_FOR_ADDON blender)
  if(HYPERSKIN_BLENDER_FOR_ADDON)
    set(work ${CMAKE_CURRENT_BINARY_DIR}/addon-test)
    add_test(NAME Blender.AddonBakesAnAnimatedMesh
      COMMAND ${HYPERSKIN_BLENDER_FOR_ADDON} -b --factory-startup --python-use-system-env --python-exit-code 1
              --python ${PROJECT_SOURCE_DIR}/tests/blender/test_addon.py -- ${work})
    add_test(NAME Blender.ReadmeExampleBakesAndExportsFbx
      COMMAND ${HYPERSKIN_BLENDER_FOR_ADDON} -b ${work}/scene.blend --python-use-system-env --python-exit-code 1
              --python ${PROJECT_SOURCE_DIR}/blender/bake_example.py -- Cylinder ${work}/example.fbx)
    set_tests_properties(Blender.AddonBakesAnAnimatedMesh Blender.ReadmeExampleBakesAndExportsFbx PROPERTIES
      ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python" TIMEOUT 600)
    set_tests_properties(Blender.ReadmeExampleBakesAndExportsFbx PROPERTIES DEPENDS Blender.AddonBakesAnAnimatedMesh
      FIXTURES_REQUIRED blender_scene)
    set_tests_properties(Blender.AddonBakesAnAnimatedMesh PROPERTIES FIXTURES_SETUP blender_scene)
  endif()
endif()
