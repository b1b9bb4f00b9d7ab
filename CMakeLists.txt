# SPDX-License-Identifier: BSD-3-Clause
cmake_minimum_required(VERSION 3.18)
project(shearcast LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(SHEARCAST_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SHEARCAST_PYTHON "Build the Python extension module" ON)
option(SHEARCAST_NATIVE_TESTS "Build the C++ unit tests in native/tests" OFF)

# enable_testing() here, at the top, so ctest run from the build directory finds the tests.
if(SHEARCAST_NATIVE_TESTS)
  enable_testing()
endif()

add_subdirectory(native)
