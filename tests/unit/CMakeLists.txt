# Unit tests of the core: one program per module, each a table of named cases.
foreach(t sim blob frame image behaviour shape file invariants snap threads tune analyst jnum)
  add_executable(${t}_test ${t}_test.c)
  target_link_libraries(${t}_test PRIVATE physarum_core)
  add_test(NAME unit.${t} COMMAND ${t}_test)
  set_tests_properties(unit.${t} PROPERTIES TIMEOUT 300 LABELS unit)
endforeach()
# The model's tests again on the strips scheduler (tests/unit/world.h): what they assert
# of the model holds under either.
foreach(t sim behaviour)
  add_test(NAME unit.${t}.strips COMMAND ${t}_test)
  set_tests_properties(unit.${t}.strips PROPERTIES TIMEOUT 300 LABELS unit
                       ENVIRONMENT PHYSARUM_TEST_SCHEDULER=strips)
endforeach()

# The AVX2 and baseline builds give the same bits: core_hashes prints the hashes of a few
# scripted runs (fixed and periodic, lit, the prefetching variants, a lattice past the
# cache threshold, a lit strips world), linked once with the core as built (its diffusion
# has an AVX2 clone and its sensory stage an AVX2 loop, chosen at run time by the CPU) and
# once with a second core built without them.
# avx2_baseline.sh compares them; it is skipped, saying so, on a CPU without AVX2.
if(NOT PHYSARUM_BASELINE_ONLY)
  physarum_core_library(physarum_core_baseline BASELINE)
  foreach(v clones baseline)
    set(core physarum_core)
    if(v STREQUAL baseline)
      set(core physarum_core_baseline)
    endif()
    add_executable(core_hashes_${v} core_hashes.c)
    target_compile_definitions(core_hashes_${v} PRIVATE CORE_VARIANT="${v}")
    target_link_libraries(core_hashes_${v} PRIVATE ${core})
  endforeach()
  add_test(NAME unit.avx2_baseline
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/avx2_baseline.sh
                   $<TARGET_FILE:core_hashes_clones> $<TARGET_FILE:core_hashes_baseline>)
  set_tests_properties(unit.avx2_baseline PROPERTIES TIMEOUT 120 LABELS unit
                       SKIP_RETURN_CODE 77)
endif()

# The client library (clients/lib): safe LCM decoding of every type, key files, replies.
if(TARGET phc)
  add_executable(phc_test phc_test.c)
  target_link_libraries(phc_test PRIVATE phc)
  add_test(NAME unit.phc COMMAND phc_test)
  set_tests_properties(unit.phc PROPERTIES TIMEOUT 60 LABELS unit)
endif()

# physarum-web's per-browser queue (clients/web/wq.c): what a slow browser can make the
# bridge hold.
if(TARGET web_proto)
  add_executable(wq_test wq_test.c)
  target_link_libraries(wq_test PRIVATE web_proto)
  add_test(NAME unit.web_queue COMMAND wq_test)
  set_tests_properties(unit.web_queue PROPERTIES TIMEOUT 60 LABELS unit)
endif()
