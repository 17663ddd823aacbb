# The simulation core: pure C, no I/O but image decoding from memory and file reading.
# physarum_core_library(NAME [BASELINE]) builds it as the static library NAME, with the
# determinism flags (top-level CMakeLists.txt) on its own sources only. BASELINE (or
# PHYSARUM_BASELINE_ONLY) compiles it without the AVX2 clone of the diffusion stage and
# the AVX2 loop of the sensory stage (sim.c, PHYSARUM_NO_CLONES): tests/unit compares
# the two builds' bits.
function(physarum_core_library name)
  cmake_parse_arguments(arg "BASELINE" "" "" ${ARGN})
  set(dir ${PROJECT_SOURCE_DIR}/server/core)
  add_library(${name} STATIC
    ${dir}/ph_err.c ${dir}/rng.c ${dir}/params.c ${dir}/shape.c ${dir}/image.c ${dir}/arena.c
    ${dir}/hash.c ${dir}/stim.c ${dir}/sim.c ${dir}/sim_motor.c ${dir}/sim_settle.c ${dir}/sim_edit.c ${dir}/sim_snap.c ${dir}/blob.c ${dir}/frame.c ${dir}/file.c ${dir}/snap.c
    ${dir}/pool.c ${dir}/tune.c ${dir}/analyst.c ${dir}/utf8.c ${dir}/jnum.c)
  target_include_directories(${name} PUBLIC ${dir})
  target_compile_options(${name} PRIVATE ${PHYSARUM_DETERMINISM_FLAGS})
  if(arg_BASELINE OR PHYSARUM_BASELINE_ONLY)
    target_compile_definitions(${name} PRIVATE PHYSARUM_NO_CLONES)
  endif()
  target_link_libraries(${name} PUBLIC PkgConfig::PNG PkgConfig::ZLIB Threads::Threads m)
endfunction()
physarum_core_library(physarum_core)

if(PHYSARUM_CORE_ONLY)
  return()
endif()

# The daemon's adapters: configuration (cJSON), protocol (msgpack), commands, telemetry
# (LCM) and the command socket (ZeroMQ). A library, so tests and fuzzers link them too.
add_library(physarum_daemon STATIC
  daemon/log.c daemon/keys.c daemon/dupkey.c daemon/config.c daemon/proto.c daemon/cmd.c daemon/tele.c daemon/conn.c daemon/srv.c daemon/endpoint.c
  daemon/world.c daemon/physd.c daemon/journal.c daemon/persist.c daemon/recover.c daemon/wake.c daemon/sig.c)
target_include_directories(physarum_daemon PUBLIC daemon)
target_link_libraries(physarum_daemon PUBLIC physarum_core physarum_msgs
  PkgConfig::ZMQ PkgConfig::MSGPACK PkgConfig::CJSON Threads::Threads)

add_executable(physarumd daemon/main.c)
target_link_libraries(physarumd PRIVATE physarum_daemon)
target_compile_definitions(physarumd PRIVATE PHYSARUMD_VERSION="${PROJECT_VERSION}")
install(TARGETS physarumd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
