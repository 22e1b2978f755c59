add_executable(hyperskin_bench hyperskin_bench.cpp)
target_link_libraries(hyperskin_bench PRIVATE hyperskin_core hyperskin_io CLI11::CLI11)
target_compile_definitions(hyperskin_bench PRIVATE HYPERSKIN_DATA_DIR="${HYPERSKIN_DATA_DIR}")
target_compile_options(hyperskin_bench PRIVATE ${HYPERSKIN_WARNINGS})
