# coopctrl's compiled control core (coopctrl._core), built by `pip install -e .` through
# scikit-build-core with nanobind; numpy's C API for the arrays. Plain C++17 loops, and two units
# (cpp/robot.cpp, cpp/closed_chain.cpp) with Pinocchio's algorithms, which the pin wheel ships
# compiled.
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

# Pinocchio from the pin wheel's prefix (cmeel.prefix: headers, libpinocchio_default with the
# algorithms instantiated for double, boost.python, which holds pinocchio's Python types) and
# Eigen's headers from cmeel-eigen in the same prefix; both are build requirements. The prefix
# is the first on the path that holds both: in a rebuild inside an existing environment the
# environment's own pin (without Eigen's headers) comes before the build environment's.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
          "import pathlib, sys; print(next(str(p) for p in (pathlib.Path(s) / 'cmeel.prefix' for s in sys.path) if (p / 'include/eigen3/Eigen/Core').exists() and (p / 'include/pinocchio').exists()))"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE cmeel_PREFIX RESULT_VARIABLE found_pinocchio)
if(NOT found_pinocchio EQUAL 0 OR NOT EXISTS "${cmeel_PREFIX}/include/eigen3/Eigen/Core")
  message(FATAL_ERROR "coopctrl's core needs the pin and cmeel-eigen wheels in its build"
                      " environment (pip install pin cmeel-eigen)")
endif()
set(boost_python "boost_python${Python_VERSION_MAJOR}${Python_VERSION_MINOR}")

# NOMINSIZE: nanobind optimises for size (-Os) by default, which slows small loops down (and
# header-only Pinocchio 8 x); NB_STATIC: nanobind's runtime linked in, one shared object
nanobind_add_module(_core NOMINSIZE NB_STATIC cpp/core.cpp cpp/robot.cpp cpp/closed_chain.cpp)
target_include_directories(_core PRIVATE "${numpy_INCLUDE_DIR}")
# only these see Pinocchio, boost and Eigen: core.cpp builds in seconds
set_source_files_properties(cpp/robot.cpp cpp/closed_chain.cpp PROPERTIES
  INCLUDE_DIRECTORIES "${cmeel_PREFIX}/include;${cmeel_PREFIX}/include/eigen3"
  COMPILE_DEFINITIONS "PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION;BOOST_MPL_LIMIT_LIST_SIZE=30;\
BOOST_MPL_LIMIT_VECTOR_SIZE=30;BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS;\
BOOST_FUSION_INVOKE_MAX_ARITY=12")
target_link_libraries(_core PRIVATE "${cmeel_PREFIX}/lib/libpinocchio_default.so"
                                    "${cmeel_PREFIX}/lib/lib${boost_python}.so")
target_compile_options(_core PRIVATE -Wall -Wextra)
# at run time the libraries of the environment's own pin wheel (site-packages/cmeel.prefix)
set_target_properties(_core PROPERTIES INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib")
install(TARGETS _core LIBRARY DESTINATION coopctrl)
