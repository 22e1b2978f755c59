# A separate project that uses the installed hyperskin package, as a user's project would (tests/CMakeLists.txt builds
# and runs it against a fresh `cmake --install` of this build). Its main.cpp is the README's "Using hyperskin from
# C++" example.
cmake_minimum_required(VERSION 3.25)
project(hyperskin_consumer LANGUAGES CXX)

find_package(hyperskin 0.2 CONFIG REQUIRED)

add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE hyperskin::core hyperskin::io)
