add_subdirectory(unit)
add_subdirectory(daemon)
add_subdirectory(bench)
add_subdirectory(fuzz)
add_subdirectory(adversary)

# The tests must be able to fail: each deliberately broken model must be caught.
add_test(NAME mutants COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/mutants/run_mutants.py
         ${CMAKE_SOURCE_DIR} --experiments)
set_tests_properties(mutants PROPERTIES TIMEOUT 600 LABELS mutants)

# One version: project(VERSION) of CMakeLists.txt is what the daemon and the Python
# package say (tests/version_test.sh).
add_test(NAME unit.version COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/version_test.sh
         $<TARGET_FILE:physarumd> ${CMAKE_SOURCE_DIR} ${PROJECT_VERSION})
set_tests_properties(unit.version PROPERTIES LABELS unit)

# cmake --install gives a usable prefix: the installed daemon, clients, jars and configs,
# checked from a temporary prefix (tests/install_test.sh), in a private network namespace.
add_test(NAME install.prefix
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh bash
                 ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${CMAKE_BINARY_DIR} ${PROJECT_VERSION})
set_tests_properties(install.prefix PROPERTIES TIMEOUT 120 LABELS install)

# The lcm-spy plugins (clients/java/spy): their drawing checked pixel by pixel against
# the frames, headless; then physarum-spy itself, with and without a display (Xvfb).
if(TARGET spy_render_test)
  set(spy_cp /usr/share/java/lcm.jar:${PHYSARUM_JAR}:${PHYSARUM_SPY_JAR}:${CMAKE_BINARY_DIR}/clients/java)
  add_test(NAME unit.spy_render
           COMMAND java -Djava.awt.headless=true -cp ${spy_cp} SpyRenderTest)
  add_test(NAME unit.spy_plugins
           COMMAND java -Djava.awt.headless=true -cp ${spy_cp} SpyRenderTest --plugins)
  set_tests_properties(unit.spy_render unit.spy_plugins PROPERTIES TIMEOUT 60 LABELS unit)
  add_test(NAME integration.spy
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/integration/spy_test.py
                   ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR})
  set_tests_properties(integration.spy PROPERTIES TIMEOUT 120 LABELS integration)
endif()

add_executable(lcm_tap integration/lcm_tap.c)
target_link_libraries(lcm_tap PRIVATE phc)

# netns_run.sh itself: the command's exit status comes back, and what it started in the
# background is gone after it (its PID namespace), so a failed test leaves no daemon.
add_test(NAME integration.netns_cleanup
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_cleanup_test.sh)
set_tests_properties(integration.netns_cleanup PROPERTIES TIMEOUT 30 LABELS integration)

add_test(NAME integration.daemon
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/daemon_test.py
                 $<TARGET_FILE:physarumd> $<TARGET_FILE:lcm_tap> ${CMAKE_SOURCE_DIR})
set_tests_properties(integration.daemon PROPERTIES TIMEOUT 300 LABELS integration)

add_test(NAME integration.clients
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/clients_test.py ${CMAKE_BINARY_DIR}
                 ${CMAKE_SOURCE_DIR})
set_tests_properties(integration.clients PROPERTIES TIMEOUT 600 LABELS integration)

# The paper's experiments at reduced scale (tests/experiments/paper.py): every check of
# every figure, on three seeds; any failure fails the test.
add_test(NAME experiments.paper
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/experiments/paper.py ${CMAKE_BINARY_DIR}
                 ${CMAKE_SOURCE_DIR} --seeds 3)
set_tests_properties(experiments.paper PROPERTIES TIMEOUT 900 LABELS experiments)

# The embedded default world stays a blob (README "The default world"): 12,000 lockstep
# steps on 3 seeds; the old 200 x 200 box without walls smeared along its edges by 4,000.
add_test(NAME integration.default_world
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/default_world.py $<TARGET_FILE:physarumd>
                 --steps 12000 --seeds 1,2,3)
set_tests_properties(integration.default_world PROPERTIES TIMEOUT 300 LABELS integration)

add_test(NAME integration.security
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/security_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(integration.security PROPERTIES TIMEOUT 300 LABELS integration)
add_subdirectory(load)

add_test(NAME integration.identity
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/identity_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(integration.identity PROPERTIES TIMEOUT 300 LABELS integration)

# The example controller of msgs/PROTOCOL.md "Writing a controller", against the daemon.
add_test(NAME integration.controller_example
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/controller_run.sh $<TARGET_FILE:physarumd>
                 ${CMAKE_SOURCE_DIR} --goal 110,100 --steps 3000)
set_tests_properties(integration.controller_example PROPERTIES TIMEOUT 120 LABELS integration)

# The world's one owner end to end: queued steps against resume and reset, a failed
# reset, and the settings the config and the telemetry command share (issue 19).
add_test(NAME integration.world
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/world_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(integration.world PROPERTIES TIMEOUT 300 LABELS integration)

# physarum-web (clients/web): the Foxglove protocol's own npm client, admission and
# hostile input, 20 clients with one that never reads, and a real browser (Chromium via
# Selenium). Each runs a real daemon and bridge in a private namespace.
foreach(mode client hostile admission load browser)
  add_test(NAME web.${mode}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                   ${CMAKE_CURRENT_SOURCE_DIR}/web/web_test.py ${CMAKE_BINARY_DIR}
                   ${CMAKE_SOURCE_DIR} ${mode})
  set_tests_properties(web.${mode} PROPERTIES TIMEOUT 120 LABELS web)
endforeach()
# The README's launcher (clients/physarum-web-netns): daemon and bridge in a named
# namespace of the test's own, the page and a command through its loopback forward.
add_test(NAME web.launcher
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh
                 ${CMAKE_CURRENT_SOURCE_DIR}/web/launcher_test.sh ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR})
set_tests_properties(web.launcher PROPERTIES TIMEOUT 60 LABELS web)

# The Python package (clients/python, issue 14): pytest suites against the real daemon,
# each in a namespace of its own, with the package and its lcm-gen classes on PYTHONPATH
# (README "The Python package"). test_<name>.py for each python.<name>.
set(py_tests ${CMAKE_SOURCE_DIR}/clients/python/tests)
set(py_env "PYTHONPATH=${CMAKE_SOURCE_DIR}/clients/python:${PHYSARUM_PY_TYPES}"
           "PHYSARUM_BUILD=${CMAKE_BINARY_DIR}" "PHYSARUM_SOURCE=${CMAKE_SOURCE_DIR}"
           "PYTHONDONTWRITEBYTECODE=1")
foreach(t commands check client telemetry spoof examples notebook install)
  set(suite test_${t}.py)
  if(t STREQUAL "notebook")
    set(suite test_examples.py -k notebook)
  elseif(t STREQUAL "examples")
    set(suite test_examples.py -k "not notebook")
  endif()
  add_test(NAME python.${t}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3 -m pytest
                   -q -p no:cacheprovider --rootdir ${py_tests} ${suite}
           WORKING_DIRECTORY ${py_tests})
  set_tests_properties(python.${t} PROPERTIES ENVIRONMENT "${py_env}" TIMEOUT 180
                       LABELS python)
endforeach()

# Several controllers in one world (issue 17): names, cleanup, lineage, --avoid, and two
# and four controllers free-running and in barrier lockstep (about 10 s).
add_test(NAME integration.multi
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/multi_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(integration.multi PROPERTIES TIMEOUT 240 LABELS integration)

# The shared lockstep barrier: the same final state hash whatever the members' timing,
# late joiners, drops with their events, refusals, and the round trip (about 10 s).
add_test(NAME integration.barrier
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/barrier_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(integration.barrier PROPERTIES TIMEOUT 240 LABELS integration)

# Several robots on one LCM group: discover finds three daemons (one with CURVE), a
# controller steers each, watch --prefix shows each apart (about 10 s).
add_test(NAME integration.discover
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/discover_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(integration.discover PROPERTIES TIMEOUT 180 LABELS integration)

# Two hosts: network namespaces A and B inside the test's own, joined by a veth pair; the
# daemon on A with CURVE, controller, discover, watch and lcm-logger on B, a montage from
# B's log (about 10 s). Its own mount namespace keeps ip netns's /run/netns private.
add_test(NAME integration.twohost
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh unshare -m
                 --propagation private /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/twohost_test.py ${CMAKE_BINARY_DIR})
set_tests_properties(integration.twohost PROPERTIES TIMEOUT 180 LABELS integration)

# Worlds that survive (issue 12), with the real daemon on real files: the crash test
# (SIGKILL at 10 moments under 4 clients; every acknowledged command in effect; the
# state equal to a lockstep twin fed the journal), then save/load/--restore round trips,
# damage (a journal cut at every byte of its last record, a bit flipped in each snapshot
# section), --replay, and a full disk (a 3 MiB tmpfs: hence the private mount namespace).
add_test(NAME integration.persist_crash
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/persist_test.py ${CMAKE_BINARY_DIR} crash)
add_test(NAME integration.persist
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/netns_run.sh
                 unshare -m --propagation private /usr/bin/python3
                 ${CMAKE_CURRENT_SOURCE_DIR}/integration/persist_test.py ${CMAKE_BINARY_DIR}
                 roundtrip damage replay analysis hostile disk load_no_journal barrier
                 check_config schedule schedule_in_step replay_load snapshot_fails gap insist)
set_tests_properties(integration.persist_crash integration.persist PROPERTIES TIMEOUT 240
                     LABELS integration)
