# libFuzzer targets, built with clang, AddressSanitizer and UBSan:
#   CC=clang cmake -S . -B build-fuzz -DPHYSARUM_FUZZ=ON && cmake --build build-fuzz
#   build-fuzz/tests/fuzz/fuzz_command -max_total_time=60 tests/fuzz/corpus/command
# Without PHYSARUM_FUZZ the same entry points are built as replay_* programs, and ctest
# runs them over the seed corpus and the kept reproducers (tests/fuzz/regressions/TARGET/),
# each reproducer NAME with the outcome it must get recorded in NAME.expect (replay.c).
# fuzz_target(NAME SOURCE) makes fuzz_NAME (with PHYSARUM_FUZZ) or replay_NAME and its
# ctest fuzz.replay.NAME over corpus/NAME and regressions/NAME; FUZZ_EXE names it.
function(fuzz_target t src)
  if(PHYSARUM_FUZZ)
    set(exe fuzz_${t})
    add_executable(${exe} ${src})
    target_compile_options(${exe} PRIVATE -fsanitize=fuzzer)
    target_link_options(${exe} PRIVATE -fsanitize=fuzzer)
  else()
    set(exe replay_${t})
    add_executable(${exe} ${src} replay.c)
    set(inputs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
      list(APPEND inputs --expected ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
    endif()
    add_test(NAME fuzz.replay.${t} COMMAND ${exe} ${inputs})
    set_tests_properties(fuzz.replay.${t} PROPERTIES TIMEOUT 120 LABELS fuzz)
  endif()
  set(FUZZ_EXE ${exe} PARENT_SCOPE)
endfunction()

foreach(t command config image snapshot journal)
  fuzz_target(${t} fuzz_${t}.c)
  target_link_libraries(${FUZZ_EXE} PRIVATE physarum_daemon)
  # the command target builds its daemon in memory with tests/daemon/memd.h
  target_include_directories(${FUZZ_EXE} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../daemon)
endforeach()

# fuzz_lcm_<type>: one target per LCM type of msgs/, each feeding arbitrary bytes to the
# clients' decode path (clients/lib phc_lcm_decode); one source, the type by a define.
# Seeds: tests/fuzz/corpus/lcm_<type>/, written by lcm_seeds (tests/fuzz/lcm_seeds.c).
set(lcm_fuzz_types flux_frame_t:PHC_FLUX_FRAME blob_t:PHC_BLOB blobs_t:PHC_BLOBS
    stimulus_t:PHC_STIMULUS stimuli_t:PHC_STIMULI status_t:PHC_STATUS event_t:PHC_EVENT)
foreach(pair ${lcm_fuzz_types})
  string(REPLACE ":" ";" pair ${pair})
  list(GET pair 0 type)
  list(GET pair 1 enum)
  fuzz_target(lcm_${type} fuzz_lcm.c)
  target_compile_definitions(${FUZZ_EXE} PRIVATE PHC_FUZZ_TYPE=${enum})
  target_include_directories(${FUZZ_EXE} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
  target_link_libraries(${FUZZ_EXE} PRIVATE phc)
endforeach()

# fuzz_web: what browsers send physarum-web, through its message handler (wsp_handle)
# into a browser's bounded queue. Seeds: tests/fuzz/corpus/web/ (messages of the
# Foxglove protocol, good and bad, split as fuzz_web.c says).
fuzz_target(web fuzz_web.c)
target_link_libraries(${FUZZ_EXE} PRIVATE web_proto)

# fuzz_log: arbitrary bytes as an lcm-logger log, through the clients' log reader
# (clients/lib/phc_log.c, physarum-snap --log). Seeds: tests/fuzz/corpus/log/, logs of
# datagrams of the lcm_* corpora (three events; one with a length beyond the file between
# them; one cut short; a NUL in a channel), grown by a fuzzing run merged into them.
fuzz_target(log fuzz_log.c)
target_link_libraries(${FUZZ_EXE} PRIVATE phc)

# lcm_seeds writes the seeds above; run by hand when a type changes.
add_executable(lcm_seeds lcm_seeds.c)
target_include_directories(lcm_seeds PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
target_link_libraries(lcm_seeds PRIVATE phc)

# persist_seeds writes the seeds of fuzz_snapshot and fuzz_journal; run by hand when a
# format of msgs/SNAPSHOT.md changes.
add_executable(persist_seeds persist_seeds.c)
target_link_libraries(persist_seeds PRIVATE physarum_daemon)
