# The daemon's command layer in process (cmd.c, proto.c): tests/daemon/*_test.c.
add_executable(cmd_test cmd_test.c)
target_include_directories(cmd_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
target_link_libraries(cmd_test PRIVATE physarum_daemon)
add_test(NAME daemon.cmd COMMAND cmd_test)
set_tests_properties(daemon.cmd PROPERTIES TIMEOUT 60 LABELS unit)

# The world's owner (world.c): the step queue against mode changes and resets, failed
# resets, and the settings the config and the telemetry command share.
add_executable(world_test world_test.c)
target_include_directories(world_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
target_link_libraries(world_test PRIVATE physarum_daemon)
add_test(NAME daemon.world COMMAND world_test)
set_tests_properties(daemon.world PROPERTIES TIMEOUT 60 LABELS unit)

# The command table as JSON, for clients' tests (clients/python/tests/test_commands.py).
add_executable(cmd_table cmd_table.c)
target_link_libraries(cmd_table PRIVATE physarum_daemon)

# Persistence on real files, in process (persist.c, recover.c, journal.c): copies of a
# live data directory recover exactly, a journal cut at every byte of its last record,
# damage refused or fallen back from, save and load.
add_executable(persist_test persist_test.c)
target_include_directories(persist_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
target_link_libraries(persist_test PRIVATE physarum_daemon)
add_test(NAME daemon.persist COMMAND persist_test)
set_tests_properties(daemon.persist PROPERTIES TIMEOUT 120 LABELS unit)

# The socket watcher (wake.c) on real pipes: quiet until a descriptor is readable, no
# wake-up lost between arming and looking, a clean stop.
add_executable(wake_test wake_test.c)
target_include_directories(wake_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
target_link_libraries(wake_test PRIVATE physarum_daemon)
add_test(NAME daemon.wake COMMAND wake_test)
set_tests_properties(daemon.wake PROPERTIES TIMEOUT 60 LABELS unit)

# The command socket with its watcher over real ZeroMQ on loopback TCP: quiet polls are
# skipped, and a request that comes then is taken at once.
add_executable(srv_test srv_test.c)
target_include_directories(srv_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
target_link_libraries(srv_test PRIVATE physarum_daemon)
add_test(NAME daemon.srv COMMAND srv_test)
set_tests_properties(daemon.srv PROPERTIES TIMEOUT 60 LABELS unit)
