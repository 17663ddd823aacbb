# The programs users reach for; each is a real client of the documented protocol, built
# on the client library (lib/phc.h) and never on the daemon's own code.
add_subdirectory(lib)

add_executable(physarum-ctl ctl.c)
target_link_libraries(physarum-ctl PRIVATE phc PkgConfig::CJSON)

add_executable(physarum-steer steer.c)
target_link_libraries(physarum-steer PRIVATE phc)

# The headless check of the lcm-spy types (tests/integration/clients_test.py).
if(TARGET physarum_java)
  set(decode_dir ${CMAKE_CURRENT_BINARY_DIR}/java)
  add_custom_command(
    OUTPUT ${decode_dir}/DecodeLog.class
    COMMAND ${CMAKE_COMMAND} -E make_directory ${decode_dir}
    COMMAND ${JAVAC} -nowarn -cp ${LCM_JAR}:${PHYSARUM_JAR} -d ${decode_dir}
            ${CMAKE_CURRENT_SOURCE_DIR}/java/DecodeLog.java
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/java/DecodeLog.java physarum_java
    COMMENT "javac: DecodeLog")
  add_custom_target(decode_log ALL DEPENDS ${decode_dir}/DecodeLog.class)
endif()

# snap draws arena walls with the core's arena.h (physarum_core comes through phc).
add_executable(physarum-snap snap.c)
target_link_libraries(physarum-snap PRIVATE phc PkgConfig::PNG m)

add_executable(physarum-keygen keygen.c)
target_link_libraries(physarum-keygen PRIVATE phc)
