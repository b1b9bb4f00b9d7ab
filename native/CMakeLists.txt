# SPDX-License-Identifier: BSD-3-Clause
# The core is a static library that never includes Python.h; bindings/ is the only code
# that sees pybind11. Every .cpp in src/ and bindings/ is part of its target, so adding
# an algorithm (one file pair per algorithm) needs no edit here.
find_package(Threads REQUIRED)

file(GLOB SHEARCAST_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(shearcast_core STATIC ${SHEARCAST_CORE_SOURCES})
target_include_directories(shearcast_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(shearcast_core PUBLIC Threads::Threads)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  # No FMA contraction anywhere: the SIMD paths (simd.hpp) reproduce the scalar code's float
  # operations bit for bit, which a contracted a * b + c in either would break (a build that
  # adds -mfma or -march would otherwise contract the baseline code).
  target_compile_options(shearcast_core PRIVATE -Wall -Wextra -Wpedantic -ffp-contract=off)
endif()
if(SHEARCAST_SANITIZE)
  target_compile_options(shearcast_core PUBLIC -fsanitize=address,undefined -fno-omit-frame-pointer
                                               -fno-sanitize-recover=undefined)
  target_link_options(shearcast_core PUBLIC -fsanitize=address,undefined)
endif()

if(SHEARCAST_PYTHON)
  find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB SHEARCAST_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bindings/*.cpp)
  pybind11_add_module(_native ${SHEARCAST_BINDING_SOURCES})
  target_link_libraries(_native PRIVATE shearcast_core)
  install(TARGETS _native LIBRARY DESTINATION shearcast)
endif()

if(SHEARCAST_NATIVE_TESTS)
  enable_testing()
  file(GLOB SHEARCAST_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.cpp)
  foreach(src ${SHEARCAST_TEST_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE shearcast_core)
    add_test(NAME ${name} COMMAND ${name})
  endforeach()
endif()
