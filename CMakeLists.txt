cmake_minimum_required(VERSION 3.18)

# The Release flags: -O3 -g by default (symbols for perf), set in the cache before
# project() so that CMake's own default (-O3 -DNDEBUG) does not replace it, and only when
# the user gave none: a -DCMAKE_C_FLAGS_RELEASE=... on the command line (or an edit of
# the cache) is kept, on this configure and the next.
if(NOT DEFINED CMAKE_C_FLAGS_RELEASE)
  set(CMAKE_C_FLAGS_RELEASE "-O3 -g" CACHE STRING
      "Flags used by the C compiler during Release builds (physarumd's default: -O3 -g)")
endif()

# The version, here only: physarumd --version and its start-up line say it (server/).
project(physarumd VERSION 0.2.0 LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
include(GNUInstallDirs)

option(PHYSARUM_WERROR "Treat warnings as errors (CI)" OFF)
option(PHYSARUM_FUZZ "Build the libFuzzer targets with ASan and UBSan (needs clang)" OFF)
option(PHYSARUM_CORE_ONLY
       "Build only the simulation core and its unit tests (needs libpng; no LCM, ZeroMQ, msgpack, cJSON)"
       OFF)
option(PHYSARUM_BASELINE_ONLY
       "Compile the core without its AVX2 code (diffusion's clone, the sensory stage's loop: baseline x86-64 only)" OFF)

add_compile_options(-Wall -Wextra -Wshadow -Wstrict-prototypes -Wcast-qual -Wno-unused-parameter)
add_compile_definitions(_POSIX_C_SOURCE=200809L _DEFAULT_SOURCE)
# Determinism: no fused multiply-add contraction, no fast-math, so that the core gives the
# same bits for the same seed and commands in every build (the AVX2 and baseline clones
# of diffusion included). They belong to whatever compiles server/core's sources
# (physarum_core_library in server/CMakeLists.txt), and to nothing else.
set(PHYSARUM_DETERMINISM_FLAGS -ffp-contract=off -fno-fast-math)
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

# The core needs libpng (and zlib, libm) only; the daemon and the clients need the rest.
# PHYSARUM_CORE_ONLY does not look for them at all.
find_package(PkgConfig REQUIRED)
pkg_check_modules(PNG REQUIRED IMPORTED_TARGET libpng)
# zlib's crc32 checksums the snapshots' sections (server/core/snap.c).
pkg_check_modules(ZLIB REQUIRED IMPORTED_TARGET zlib)
# The core's worker pool (server/core/pool.c) runs on pthreads.
find_package(Threads REQUIRED)
if(NOT PHYSARUM_CORE_ONLY)
  pkg_check_modules(LCM REQUIRED IMPORTED_TARGET lcm)
  pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)
  pkg_check_modules(MSGPACK REQUIRED IMPORTED_TARGET msgpack)
  pkg_check_modules(CJSON REQUIRED IMPORTED_TARGET libcjson)
endif()

# cmake --install: programs to bin/, the jars of the LCM types and of the lcm-spy plugins
# to share/physarumd/java (where the installed physarum-spy looks), the configs to
# share/physarumd/configs, the .lcm types to share/physarumd/lcm, the docs to
# share/doc/physarumd. tests/install_test.sh checks the result.
set(PHYSARUM_INSTALL_JAVADIR ${CMAKE_INSTALL_DATADIR}/physarumd/java)

enable_testing()
if(PHYSARUM_CORE_ONLY)
  add_subdirectory(server)
  add_subdirectory(tests/unit)
else()
  add_subdirectory(msgs)
  add_subdirectory(server)
  add_subdirectory(clients)
  add_subdirectory(tests)
  # The rest of the install (server/, clients/ and msgs/ install the programs and jars).
  install(DIRECTORY configs/ DESTINATION ${CMAKE_INSTALL_DATADIR}/physarumd/configs)
  install(FILES README.md msgs/PROTOCOL.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
  install(FILES clients/examples/controller.py DESTINATION ${CMAKE_INSTALL_DOCDIR}/examples)
endif()
