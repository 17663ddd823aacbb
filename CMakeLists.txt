cmake_minimum_required(VERSION 3.18)
# The version, here only: physarumd --version and its start-up line say it (server/).
project(physarumd VERSION 0.2.0 LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# Determinism: no fused multiply-add contraction, no fast-math, so one build gives the
# same bits for the same seed and commands. -O2 vectorises the diffusion loops.
add_compile_options(-Wall -Wextra -Wshadow -Wstrict-prototypes -Wno-unused-parameter
                    -ffp-contract=off -fno-fast-math)
add_compile_definitions(_POSIX_C_SOURCE=200809L _DEFAULT_SOURCE)
set(CMAKE_C_FLAGS_RELEASE "-O3 -g")
option(PHYSARUM_WERROR "Treat warnings as errors (CI)" OFF)
option(PHYSARUM_FUZZ "Build the libFuzzer targets with ASan and UBSan (needs clang)" OFF)
if(PHYSARUM_FUZZ)
  # fuzzer-no-link on everything: libFuzzer is guided by the coverage of the code a target
  # reaches (the core, the daemon's adapters, the client library), not of its harness
  # alone. The targets link -fsanitize=fuzzer (tests/fuzz/CMakeLists.txt).
  add_compile_options(-fsanitize=address,undefined,fuzzer-no-link -fno-omit-frame-pointer
                      -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()
if(PHYSARUM_WERROR)
  add_compile_options(-Werror)
endif()

find_package(PkgConfig REQUIRED)
pkg_check_modules(PNG REQUIRED IMPORTED_TARGET libpng)
pkg_check_modules(LCM REQUIRED IMPORTED_TARGET lcm)
pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)
pkg_check_modules(MSGPACK REQUIRED IMPORTED_TARGET msgpack)
pkg_check_modules(CJSON REQUIRED IMPORTED_TARGET libcjson)
pkg_check_modules(ZLIB REQUIRED IMPORTED_TARGET zlib)

find_package(Threads REQUIRED)
enable_testing()
add_subdirectory(msgs)
add_subdirectory(server)
add_subdirectory(clients)
add_subdirectory(tests)
