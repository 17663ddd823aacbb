# Unit tests of the core: one program per module, each a table of named cases.
foreach(t sim blob frame image behaviour)
  add_executable(${t}_test ${t}_test.c)
  target_link_libraries(${t}_test PRIVATE physarum_core)
  add_test(NAME unit.${t} COMMAND ${t}_test)
  set_tests_properties(unit.${t} PROPERTIES TIMEOUT 300 LABELS unit)
endforeach()
