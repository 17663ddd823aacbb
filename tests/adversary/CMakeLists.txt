# Attack tests (label `adversary`): what a hostile client, config or file system can do
# to the daemon, each bounded in time and refused with the right error.

# adversary.cpu: the costliest requests and configs within the size limits are cheap.
add_executable(cpu_test cpu_test.c)
target_include_directories(cpu_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit
                           ${CMAKE_CURRENT_SOURCE_DIR}/../daemon)
target_link_libraries(cpu_test PRIVATE physarum_daemon)
add_test(NAME adversary.cpu COMMAND cpu_test)
set_tests_properties(adversary.cpu PROPERTIES TIMEOUT 120 LABELS adversary)

# adversary.bounds: attacks on the command port (unfinished multi-part messages, unread
# replies, queued steps, connections, garbage events, tiny rates), each judged by RSS,
# a well-behaved client's round trips and recovery. The full version (four times the
# bytes): tests/integration/netns_run.sh /usr/bin/python3 tests/adversary/bounds_test.py build --full
add_test(NAME adversary.bounds
         COMMAND ${CMAKE_SOURCE_DIR}/tests/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/bounds_test.py ${CMAKE_BINARY_DIR})
# It runs alone: its bound is a 20 ms p99 on a 2-core machine, and beside another test's
# processes (ctest -j2) it twice measured the neighbour instead (20.22 ms).
set_tests_properties(adversary.bounds PROPERTIES TIMEOUT 180 LABELS adversary RUN_SERIAL TRUE)

# adversary.churn: peers that come and go (thousands of names, one request each): a log
# line each departing peer causes is paced and every departure still accounted for; names
# past the client table do not grow the daemon.
add_test(NAME adversary.churn
         COMMAND ${CMAKE_SOURCE_DIR}/tests/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/churn_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(adversary.churn PROPERTIES TIMEOUT 120 LABELS adversary)

# adversary.spoof (issue 10): hostile LCM telemetry, published with the real transport by
# lcm_spoof, against ctl watch, free-running steer and live snap: none crashes, none grows
# by more than 8 MiB on thousands of truncated messages, steer does not arrive on a
# spoofed descriptor, ctl prints no raw control characters.
add_executable(lcm_spoof lcm_spoof.c)
target_link_libraries(lcm_spoof PRIVATE physarum_msgs)
add_test(NAME adversary.spoof
         COMMAND ${CMAKE_SOURCE_DIR}/tests/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/spoof_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(adversary.spoof PROPERTIES TIMEOUT 120 LABELS adversary)

# adversary.files: a FIFO, /dev/zero, a directory, symlinks to them or a file too large
# as the config, a key file or the arena image, at start-up and (the arena) at run time;
# secret key files others may read, and public keys given as secret keys.
add_test(NAME adversary.files
         COMMAND ${CMAKE_SOURCE_DIR}/tests/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/files_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(adversary.files PROPERTIES TIMEOUT 120 LABELS adversary)

# lcm_verdict: phc_lcm_decode's verdict on datagrams, against which the Python package's
# decoder is compared (clients/python/tests/test_check.py: both refuse the same).
add_executable(lcm_verdict lcm_verdict.c)
target_link_libraries(lcm_verdict PRIVATE phc)
