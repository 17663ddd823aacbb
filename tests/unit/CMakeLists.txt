# Unit tests of the core: one program per module, each a table of named cases.
foreach(t sim blob frame image behaviour shape file invariants snap)
  add_executable(${t}_test ${t}_test.c)
  target_link_libraries(${t}_test PRIVATE physarum_core)
  add_test(NAME unit.${t} COMMAND ${t}_test)
  set_tests_properties(unit.${t} PROPERTIES TIMEOUT 300 LABELS unit)
endforeach()

# The client library (clients/lib): safe LCM decoding of every type, key files, replies.
add_executable(phc_test phc_test.c)
target_link_libraries(phc_test PRIVATE phc)
add_test(NAME unit.phc COMMAND phc_test)
set_tests_properties(unit.phc PROPERTIES TIMEOUT 60 LABELS unit)
