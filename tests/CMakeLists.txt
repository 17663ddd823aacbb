add_subdirectory(unit)
add_subdirectory(bench)

add_test(NAME integration.cli COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/cli_test.sh
         $<TARGET_FILE:physarumd>)
set_tests_properties(integration.cli PROPERTIES TIMEOUT 120 LABELS integration)

# The tests must be able to fail: each deliberately broken model must be caught.
add_test(NAME mutants COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/mutants/run_mutants.py
         ${CMAKE_SOURCE_DIR})
set_tests_properties(mutants PROPERTIES TIMEOUT 600 LABELS mutants)
