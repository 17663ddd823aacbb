# The load and soak tools: programs that drive a running physarumd and print figures,
# exiting non-zero when a check fails. run.sh starts the daemon for them; ctest runs
# short versions (the full ones are documented in the README, "Load and soak").
foreach(t load soak)
  add_executable(physarum-${t} ${t}.c)
  target_link_libraries(physarum-${t} PRIVATE physarum_daemon Threads::Threads)
endforeach()

add_test(NAME load.short
         COMMAND ${CMAKE_SOURCE_DIR}/tests/integration/netns_run.sh
                 ${CMAKE_CURRENT_SOURCE_DIR}/run.sh load ${CMAKE_BINARY_DIR} --clients 32 --requests 400)
set_tests_properties(load.short PROPERTIES TIMEOUT 300 LABELS load)
add_test(NAME soak.short
         COMMAND ${CMAKE_SOURCE_DIR}/tests/integration/netns_run.sh
                 ${CMAKE_CURRENT_SOURCE_DIR}/run.sh soak ${CMAKE_BINARY_DIR} --steps 60000)
set_tests_properties(soak.short PROPERTIES TIMEOUT 300 LABELS load)
