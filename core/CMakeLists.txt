find_package(glm REQUIRED)
find_package(simdjson REQUIRED)

# The CIE 1931 colour-matching functions become a C++ initializer list at configure time.
set(_cmf_csv ${CMAKE_CURRENT_SOURCE_DIR}/data/cie1931_2deg_1nm.csv)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${_cmf_csv})
file(STRINGS ${_cmf_csv} _cmf_rows REGEX "^[0-9]")
set(_cmf_inc "// Generated from core/data/cie1931_2deg_1nm.csv by core/CMakeLists.txt.\n")
foreach(_row IN LISTS _cmf_rows)
  string(APPEND _cmf_inc "{${_row}},\n")
endforeach()
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/generated/cie1931_cmf.inc CONTENT "${_cmf_inc}")

set(ZR_SOURCES
  src/read.cpp        # the scene format: JSON text and buffers into a zr_scene
  src/transform.cpp   # camera, model matrices, vertices to clip space
  src/clip.cpp        # back faces, view volume, near and guard-band clipping
  src/raster.cpp      # coverage (top-left rule) and the depth buffer
  src/shade.cpp       # illumination model, shading modes, resolve
  src/color.cpp       # color models
  src/primitives.cpp  # cube, sphere, pyramid, plane
  src/render.cpp      # zr_render: checks and the stage order
)
list(TRANSFORM ZR_SOURCES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
add_library(zraster SHARED ${ZR_SOURCES})
target_include_directories(zraster
  PUBLIC include
  PRIVATE src ${CMAKE_CURRENT_BINARY_DIR}/generated)
find_package(Threads REQUIRED)
target_link_libraries(zraster PRIVATE glm::glm simdjson::simdjson Threads::Threads)
target_compile_features(zraster PRIVATE cxx_std_17)
target_compile_definitions(zraster PRIVATE ZR_CORE_VERSION="${PROJECT_VERSION}")
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(zraster PRIVATE -Wall -Wextra -Wpedantic
    # No fused multiply-add on any path: every SIMD copy of the lighting gives the same
    # bits. sqrt need not set errno, nor compares trap: then the lighting loops vectorize.
    -ffp-contract=off -fno-math-errno -fno-trapping-math)
  # Only the zr_* functions of zraster.h are exported.
  target_link_options(zraster PRIVATE -Wl,--version-script=${CMAKE_CURRENT_SOURCE_DIR}/zraster.map)
endif()

if(ZR_BUILD_TESTS)
  add_executable(zraster_core_test tests/test_core.c)  # C, so the header is proven plain C
  target_link_libraries(zraster_core_test PRIVATE zraster m)
  set_target_properties(zraster_core_test PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON)
  add_test(NAME core COMMAND zraster_core_test)

  # Every input the fuzzer keeps, and every crash it ever found, replayed on each build.
  add_executable(zraster_fuzz_replay fuzz/fuzz_render.cpp fuzz/replay_main.cpp)
  target_link_libraries(zraster_fuzz_replay PRIVATE zraster)
  target_compile_features(zraster_fuzz_replay PRIVATE cxx_std_17)
  add_test(NAME fuzz_regressions
           COMMAND zraster_fuzz_replay ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/crashes)
endif()

if(ZR_FUZZ)
  add_executable(zraster_fuzz fuzz/fuzz_render.cpp ${ZR_SOURCES})
  target_include_directories(zraster_fuzz PRIVATE include src ${CMAKE_CURRENT_BINARY_DIR}/generated)
  target_link_libraries(zraster_fuzz PRIVATE glm::glm simdjson::simdjson Threads::Threads)
  target_compile_features(zraster_fuzz PRIVATE cxx_std_17)
  target_compile_definitions(zraster_fuzz PRIVATE ZR_CORE_VERSION="${PROJECT_VERSION}")
  target_compile_options(zraster_fuzz PRIVATE -fsanitize=fuzzer -ffp-contract=off -fno-math-errno -fno-trapping-math)
  target_link_options(zraster_fuzz PRIVATE -fsanitize=fuzzer)
endif()
