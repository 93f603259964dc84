# pinavoid._core._ext: the compiled avoidance step (nanobind), built by scikit-build-core.
# Pinocchio, Coal, Boost.Python and Eigen come from the pip wheels (cmeel prefix) of the
# build environment; the same `pin` version must be installed at run time (pyproject pins it).
cmake_minimum_required(VERSION 3.18)
project(pinavoid_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# -O2 without -g: the Pinocchio headers are heavy, keep the build short
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")

find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)

# the cmeel prefix of the pip wheels (pin, coal, cmeel-eigen, cmeel-boost, ...)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
  OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE
  ERROR_QUIET COMMAND_ERROR_IS_FATAL ANY)
list(PREPEND CMAKE_PREFIX_PATH ${CMEEL_PREFIX})
message(STATUS "cmeel prefix: ${CMEEL_PREFIX}")

find_package(pinocchio REQUIRED)
find_package(coal REQUIRED)
find_package(Boost REQUIRED COMPONENTS python${Python_VERSION_MAJOR}${Python_VERSION_MINOR})

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
find_package(nanobind CONFIG REQUIRED)

# NOMINSIZE: nanobind would add -Os, which keeps Eigen's small products out of line
nanobind_add_module(_ext NB_STATIC NOMINSIZE src/pinavoid/_core/bindings.cpp)
target_include_directories(_ext PRIVATE src/pinavoid/_core)
target_link_libraries(_ext PRIVATE pinocchio::pinocchio_default coal::coal
  Boost::python${Python_VERSION_MAJOR}${Python_VERSION_MINOR})
# installed as site-packages/pinavoid/_core/_ext*.so: find the wheels' libraries beside it
set_target_properties(_ext PROPERTIES INSTALL_RPATH "$ORIGIN/../../cmeel.prefix/lib"
  BUILD_WITH_INSTALL_RPATH ON)
target_compile_definitions(_ext PRIVATE PINAVOID_PIN_VERSION="${pinocchio_VERSION}")
install(TARGETS _ext LIBRARY DESTINATION pinavoid/_core)

# the pin version the module was built against, checked at import before loading _ext
file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/_build.py"
  "\"\"\"Written by the build: the Pinocchio version pinavoid._core._ext was compiled against.\"\"\"\n\nPIN_VERSION = \"${pinocchio_VERSION}\"\n")
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/_build.py" DESTINATION pinavoid/_core)

# the shipped robot descriptions (found at run time as pinavoid/_robots)
install(DIRECTORY robots/ DESTINATION pinavoid/_robots)
