# The simulation core: pure C, no I/O but image decoding from memory and file reading.
add_library(physarum_core STATIC
  core/ph_err.c core/rng.c core/params.c core/shape.c core/image.c core/arena.c
  core/hash.c core/stim.c core/sim.c core/blob.c core/frame.c)
target_include_directories(physarum_core PUBLIC core)
target_link_libraries(physarum_core PUBLIC PkgConfig::PNG m)

add_executable(physarumd daemon/main.c)
target_link_libraries(physarumd PRIVATE physarum_core)
