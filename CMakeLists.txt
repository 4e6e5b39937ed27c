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

  # zlib-ng's zlib-compatible library, which `zraster serve` preloads in zlib's place: its
  # level 2 deflates the 1080p PNG in ~32 ms where zlib's level 1 takes ~48, and smaller
  # (docs/performance.md). The source is the one bundled in the zlib-ng package's sdist on
  # PyPI. Without it (ZR_ZLIB_NG=OFF, or no way to fetch it) the service keeps the system's zlib.
  option(ZR_ZLIB_NG "Build zlib-ng (zlib-compatible) into the package for zraster serve" ON)
  if(ZR_ZLIB_NG AND CMAKE_SYSTEM_NAME STREQUAL "Linux")
    set(_zr_zlib_ng_url https://files.pythonhosted.org/packages/25/c8/2914b13c7972dccf8774947ffe781b761b483aa190e55a4aa89886982daa/zlib_ng-1.1.0.tar.gz)
    set(_zr_zlib_ng_sha256 08a3a8468d4f130e3dc80d28ec42fcc7a878a57dfed616233e791066327d78a3)
    set(_zr_zlib_ng_tar ${CMAKE_CURRENT_BINARY_DIR}/zlib_ng-1.1.0.tar.gz)
    if(NOT EXISTS ${_zr_zlib_ng_tar})
      file(DOWNLOAD ${_zr_zlib_ng_url} ${_zr_zlib_ng_tar}.part STATUS _zr_fetched)
      list(GET _zr_fetched 0 _zr_fetch_code)
      if(_zr_fetch_code EQUAL 0)
        file(SHA256 ${_zr_zlib_ng_tar}.part _zr_fetched_sha256)
        if(NOT _zr_fetched_sha256 STREQUAL _zr_zlib_ng_sha256)
          message(FATAL_ERROR "zlib-ng: ${_zr_zlib_ng_url} has SHA256 ${_zr_fetched_sha256}, not ${_zr_zlib_ng_sha256}")
        endif()
        file(RENAME ${_zr_zlib_ng_tar}.part ${_zr_zlib_ng_tar})
      else()
        file(REMOVE ${_zr_zlib_ng_tar}.part)
        message(WARNING "zlib-ng: cannot fetch ${_zr_zlib_ng_url} (${_zr_fetched}): "
                        "zraster serve will deflate with the system's zlib")
      endif()
    endif()
  endif()
  if(ZR_ZLIB_NG AND EXISTS ${_zr_zlib_ng_tar})
    include(ExternalProject)
    set(_zr_zlib_ng ${CMAKE_CURRENT_BINARY_DIR}/zlib-ng/libz.so.1)
    ExternalProject_Add(zlib_ng
      URL ${_zr_zlib_ng_tar}
      URL_HASH SHA256=${_zr_zlib_ng_sha256}
      DOWNLOAD_EXTRACT_TIMESTAMP ON
      SOURCE_SUBDIR src/zlib_ng/zlib-ng  # zlib-ng 2.3.3
      CMAKE_ARGS -DCMAKE_BUILD_TYPE=Release -DCMAKE_C_COMPILER=${CMAKE_C_COMPILER}
                 -DCMAKE_INSTALL_PREFIX=<INSTALL_DIR> -DCMAKE_INSTALL_LIBDIR=lib -DBUILD_SHARED_LIBS=ON
                 -DZLIB_COMPAT=ON -DWITH_RUNTIME_CPU_DETECTION=ON -DWITH_NATIVE_INSTRUCTIONS=OFF
                 -DZLIB_ENABLE_TESTS=OFF -DZLIBNG_ENABLE_TESTS=OFF -DWITH_GTEST=OFF
      INSTALL_COMMAND ${CMAKE_COMMAND} --build <BINARY_DIR> --target install
      # the library itself under its soname: the install has that name as a symbolic link
      COMMAND ${CMAKE_COMMAND} -E copy <INSTALL_DIR>/lib/libz.so.1 ${_zr_zlib_ng}
      BUILD_BYPRODUCTS ${_zr_zlib_ng})
    install(FILES ${_zr_zlib_ng} DESTINATION zraster/zlib-ng)
  endif()
endif()
