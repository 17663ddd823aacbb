add_subdirectory(unit)
add_subdirectory(bench)

add_test(NAME integration.cli COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/integration/cli_test.sh
         $<TARGET_FILE:physarumd>)
set_tests_properties(integration.cli PROPERTIES TIMEOUT 120 LABELS integration)
