# zraster: the C++ core alone (cmake -S . -B build && cmake --build build && ctest --test-dir build)
# or, through scikit-build-core, the Python package with the core inside (pip install .).
cmake_minimum_required(VERSION 3.18)
project(zraster VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

if(SKBUILD)
  set(_zr_tests OFF)
else()
  set(_zr_tests ON)
endif()
option(ZR_BUILD_TESTS "Build the core's own tests (ctest)" ${_zr_tests})
option(ZR_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(ZR_FUZZ "Build the libFuzzer target (clang)" OFF)
if(ZR_SANITIZE OR ZR_FUZZ)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()
if(ZR_BUILD_TESTS)
  enable_testing()
endif()

add_subdirectory(core)

if(SKBUILD)
  # cffi's declarations of the header, parsed now rather than at every import.
  find_package(Python COMPONENTS Interpreter REQUIRED)
  set(_zr_ffi ${CMAKE_CURRENT_BINARY_DIR}/_ffi.py)
  add_custom_command(OUTPUT ${_zr_ffi}
    COMMAND Python::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/service/ffi_build.py
            ${CMAKE_CURRENT_SOURCE_DIR}/core/include/zraster.h ${_zr_ffi}
    DEPENDS core/include/zraster.h service/ffi_build.py VERBATIM)
  add_custom_target(zraster_ffi ALL DEPENDS ${_zr_ffi})
  # The package finds these next to its modules through importlib.resources.
  install(TARGETS zraster LIBRARY DESTINATION zraster)
  install(FILES core/include/zraster.h ${_zr_ffi} DESTINATION zraster)
endif()
