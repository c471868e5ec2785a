# A tiny project built against an installed gaitflow:
#   cmake --install build --prefix /opt/gaitflow
#   cmake -S examples/consumer -B consumer-build -DCMAKE_PREFIX_PATH=/opt/gaitflow
#   cmake --build consumer-build && consumer-build/gaitflow_consumer [store.h5]
cmake_minimum_required(VERSION 3.25)
project(gaitflow_consumer LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

find_package(gaitflow 0.1 REQUIRED)

add_executable(gaitflow_consumer main.cpp)
# gaitflow::pipelines brings gaitflow::nodes, gaitflow::engine and gaitflow::arch (Eigen's
# alignment pinned), so this file's Eigen types match the library's with this project's own flags:
# no -march=native is forced on it (gaitflow_ARCH_FLAGS names the library's, to opt in).
target_link_libraries(gaitflow_consumer PRIVATE gaitflow::pipelines)
