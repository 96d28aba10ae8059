# coopctrl's compiled control core (coopctrl._core), built by `pip install -e .` through
# scikit-build-core with nanobind; numpy's C API for the arrays. Plain C++17 loops.
cmake_minimum_required(VERSION 3.18)
project(coopctrl_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import numpy; print(numpy.get_include())"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE numpy_INCLUDE_DIR)

# NOMINSIZE: nanobind optimises for size (-Os) by default, which slows small loops down;
# NB_STATIC: nanobind's runtime linked in, one shared object to install
nanobind_add_module(_core NOMINSIZE NB_STATIC cpp/core.cpp)
target_include_directories(_core PRIVATE "${numpy_INCLUDE_DIR}")
target_compile_options(_core PRIVATE -Wall -Wextra)
install(TARGETS _core LIBRARY DESTINATION coopctrl)
