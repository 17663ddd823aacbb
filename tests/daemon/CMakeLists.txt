# The daemon's layers in process, one program per module: tests/daemon/NAME_test.c,
# registered as daemon.NAME.
function(daemon_test name timeout)
  add_executable(${name}_test ${name}_test.c)
  target_include_directories(${name}_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../unit)
  target_link_libraries(${name}_test PRIVATE physarum_daemon)
  add_test(NAME daemon.${name} COMMAND ${name}_test)
  set_tests_properties(daemon.${name} PROPERTIES TIMEOUT ${timeout} LABELS unit)
endfunction()

# The command layer (cmd.c, proto.c): every command, its reply and its refusals.
daemon_test(cmd 60)

# The world's owner (world.c): the step queue against mode changes and resets, failed
# resets, and the settings the config and the telemetry command share.
daemon_test(world 60)

# The command table as JSON, for clients' tests (clients/python/tests/test_commands.py).
add_executable(cmd_table cmd_table.c)
target_link_libraries(cmd_table PRIVATE physarum_daemon)

# Persistence on real files (persist.c, recover.c, journal.c): copies of a live data
# directory recover exactly, a journal cut at every byte of its last record, damage
# refused or fallen back from, save and load.
daemon_test(persist 120)

# The socket watcher (wake.c) on real pipes: quiet until a descriptor is readable, no
# wake-up lost between arming and looking, a clean stop.
daemon_test(wake 60)

# The command socket with its watcher over real ZeroMQ on loopback TCP: quiet polls are
# skipped, and a request that comes then is taken at once.
daemon_test(srv 60)
