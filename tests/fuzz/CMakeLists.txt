# libFuzzer targets, built with clang, AddressSanitizer and UBSan:
#   CC=clang cmake -S . -B build-fuzz -DPHYSARUM_FUZZ=ON && cmake --build build-fuzz
#   build-fuzz/tests/fuzz/fuzz_command -max_total_time=60 tests/fuzz/corpus/command
# Without PHYSARUM_FUZZ the same entry points are built as replay_* programs, and ctest
# runs them over the seed corpus and the kept reproducers (tests/fuzz/regressions/).
foreach(t command config image)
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
