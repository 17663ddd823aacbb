# The programs users reach for; each is a real client of the documented protocol.
add_executable(physarum-ctl ctl.c)
target_link_libraries(physarum-ctl PRIVATE physarum_daemon)

add_executable(physarum-steer steer.c)
target_link_libraries(physarum-steer PRIVATE physarum_daemon)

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

add_executable(physarum-snap snap.c)
target_link_libraries(physarum-snap PRIVATE physarum_msgs physarum_core PkgConfig::PNG m)

add_executable(physarum-keygen keygen.c)
target_link_libraries(physarum-keygen PRIVATE physarum_daemon)
