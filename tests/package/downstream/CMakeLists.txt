# A tiny downstream project that consumes an installed dial through find_package (the README's usage).
cmake_minimum_required(VERSION 3.21)
project(dial_downstream LANGUAGES CXX)
find_package(dial 0.1 REQUIRED)
add_executable(app ../app.cpp)
target_link_libraries(app PRIVATE dial::dial)
