# libFuzzer targets, built with clang, AddressSanitizer and UBSan:
#   CC=clang cmake -S . -B build-fuzz -DPHYSARUM_FUZZ=ON && cmake --build build-fuzz
#   build-fuzz/tests/fuzz/fuzz_command -max_total_time=60 tests/fuzz/corpus/command
# Without PHYSARUM_FUZZ the same entry points are built as replay_* programs, and ctest
# runs them over the seed corpus and the kept reproducers (tests/fuzz/regressions/).
foreach(t command config image snapshot journal)
  if(PHYSARUM_FUZZ)
    add_executable(fuzz_${t} fuzz_${t}.c)
    target_link_libraries(fuzz_${t} PRIVATE physarum_daemon)
    target_compile_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(replay_${t} fuzz_${t}.c replay.c)
    target_link_libraries(replay_${t} PRIVATE physarum_daemon)
    set(inputs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
      list(APPEND inputs ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
    endif()
    add_test(NAME fuzz.replay.${t} COMMAND replay_${t} ${inputs})
    set_tests_properties(fuzz.replay.${t} PROPERTIES TIMEOUT 120 LABELS fuzz)
  endif()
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
  set(t lcm_${type})
  if(PHYSARUM_FUZZ)
    set(exe fuzz_${t})
    add_executable(${exe} fuzz_lcm.c)
    target_compile_options(${exe} PRIVATE -fsanitize=fuzzer)
    target_link_options(${exe} PRIVATE -fsanitize=fuzzer)
  else()
    set(exe replay_${t})
    add_executable(${exe} fuzz_lcm.c replay.c)
    set(inputs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
      list(APPEND inputs ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
    endif()
    add_test(NAME fuzz.replay.${t} COMMAND ${exe} ${inputs})
    set_tests_properties(fuzz.replay.${t} PROPERTIES TIMEOUT 120 LABELS fuzz)
  endif()
  target_compile_definitions(${exe} PRIVATE PHC_FUZZ_TYPE=${enum})
  target_include_directories(${exe} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
  target_link_libraries(${exe} PRIVATE phc)
endforeach()

# lcm_seeds writes the seeds above; run by hand when a type changes.
add_executable(lcm_seeds lcm_seeds.c)
target_include_directories(lcm_seeds PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
target_link_libraries(lcm_seeds PRIVATE phc)

# persist_seeds writes the seeds of fuzz_snapshot and fuzz_journal; run by hand when a
# format of msgs/SNAPSHOT.md changes.
add_executable(persist_seeds persist_seeds.c)
target_link_libraries(persist_seeds PRIVATE physarum_daemon)
