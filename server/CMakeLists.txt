# The simulation core: pure C, no I/O but image decoding from memory and file reading.
add_library(physarum_core STATIC
  core/ph_err.c core/rng.c core/params.c core/shape.c core/image.c core/arena.c
  core/hash.c core/stim.c core/sim.c core/blob.c core/frame.c core/file.c core/snap.c)
target_include_directories(physarum_core PUBLIC core)
target_link_libraries(physarum_core PUBLIC PkgConfig::PNG PkgConfig::ZLIB m)

# The daemon's adapters: configuration (cJSON), protocol (msgpack), commands, telemetry
# (LCM) and the command socket (ZeroMQ). A library, so tests and fuzzers link them too.
add_library(physarum_daemon STATIC
  daemon/log.c daemon/keys.c daemon/dupkey.c daemon/config.c daemon/proto.c daemon/cmd.c daemon/tele.c daemon/conn.c daemon/srv.c daemon/endpoint.c
  daemon/world.c daemon/physd.c daemon/journal.c daemon/persist.c daemon/recover.c)
target_include_directories(physarum_daemon PUBLIC daemon)
target_link_libraries(physarum_daemon PUBLIC physarum_core physarum_msgs
  PkgConfig::ZMQ PkgConfig::MSGPACK PkgConfig::CJSON Threads::Threads)

add_executable(physarumd daemon/main.c)
target_link_libraries(physarumd PRIVATE physarum_daemon)
target_compile_definitions(physarumd PRIVATE PHYSARUMD_VERSION="${PROJECT_VERSION}")
