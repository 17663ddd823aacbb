# CMake generated Testfile for 
# Source directory: /work/main/tests/unit
# Build directory: /work/main/build/tests/unit
# 
# This file includes the relevant testing commands required for 
# testing this directory and lists subdirectories to be tested as well.
add_test(unit.sim "/work/main/build/tests/unit/sim_test")
set_tests_properties(unit.sim PROPERTIES  LABELS "unit" TIMEOUT "300" _BACKTRACE_TRIPLES "/work/main/tests/unit/CMakeLists.txt;5;add_test;/work/main/tests/unit/CMakeLists.txt;0;")
add_test(unit.blob "/work/main/build/tests/unit/blob_test")
set_tests_properties(unit.blob PROPERTIES  LABELS "unit" TIMEOUT "300" _BACKTRACE_TRIPLES "/work/main/tests/unit/CMakeLists.txt;5;add_test;/work/main/tests/unit/CMakeLists.txt;0;")
add_test(unit.frame "/work/main/build/tests/unit/frame_test")
set_tests_properties(unit.frame PROPERTIES  LABELS "unit" TIMEOUT "300" _BACKTRACE_TRIPLES "/work/main/tests/unit/CMakeLists.txt;5;add_test;/work/main/tests/unit/CMakeLists.txt;0;")
add_test(unit.image "/work/main/build/tests/unit/image_test")
set_tests_properties(unit.image PROPERTIES  LABELS "unit" TIMEOUT "300" _BACKTRACE_TRIPLES "/work/main/tests/unit/CMakeLists.txt;5;add_test;/work/main/tests/unit/CMakeLists.txt;0;")
add_test(unit.behaviour "/work/main/build/tests/unit/behaviour_test")
set_tests_properties(unit.behaviour PROPERTIES  LABELS "unit" TIMEOUT "300" _BACKTRACE_TRIPLES "/work/main/tests/unit/CMakeLists.txt;5;add_test;/work/main/tests/unit/CMakeLists.txt;0;")
