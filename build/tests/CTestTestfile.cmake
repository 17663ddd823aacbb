# CMake generated Testfile for 
# Source directory: /work/main/tests
# Build directory: /work/main/build/tests
# 
# This file includes the relevant testing commands required for 
# testing this directory and lists subdirectories to be tested as well.
add_test(integration.cli "/work/main/tests/integration/cli_test.sh" "/work/main/build/server/physarumd")
set_tests_properties(integration.cli PROPERTIES  LABELS "integration" TIMEOUT "120" _BACKTRACE_TRIPLES "/work/main/tests/CMakeLists.txt;4;add_test;/work/main/tests/CMakeLists.txt;0;")
subdirs("unit")
subdirs("bench")
