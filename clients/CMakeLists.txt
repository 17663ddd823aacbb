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

  # The lcm-spy plugins (java/spy): flux frames as images, blobs as drawings. physarum-spy
  # puts this jar on lcm-spy's classpath, where spy finds the SpyPlugin classes.
  set(spy_sources BlobsSpyPlugin BlobsView FluxSpyPlugin FluxView Launch LiveView)
  list(TRANSFORM spy_sources PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/java/spy/)
  list(TRANSFORM spy_sources APPEND .java)
  set(spy_dir ${CMAKE_CURRENT_BINARY_DIR}/spy)
  set(PHYSARUM_SPY_JAR ${CMAKE_CURRENT_BINARY_DIR}/physarum_spy.jar CACHE INTERNAL "")
  add_custom_command(
    OUTPUT ${PHYSARUM_SPY_JAR}
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${spy_dir}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${spy_dir}
    COMMAND ${JAVAC} -Xlint:all -Werror -cp ${LCM_JAR}:${PHYSARUM_JAR} -d ${spy_dir} ${spy_sources}
    COMMAND ${JAR} cf ${PHYSARUM_SPY_JAR} -C ${spy_dir} .
    DEPENDS ${spy_sources} physarum_java ${PHYSARUM_JAR}
    COMMENT "javac: lcm-spy plugins")
  add_custom_target(physarum_spy_jar ALL DEPENDS ${PHYSARUM_SPY_JAR})
  install(FILES ${PHYSARUM_SPY_JAR} DESTINATION ${PHYSARUM_INSTALL_JAVADIR})

  # Their headless test (tests/CMakeLists.txt unit.spy_render).
  add_custom_command(
    OUTPUT ${decode_dir}/SpyRenderTest.class
    COMMAND ${CMAKE_COMMAND} -E make_directory ${decode_dir}
    COMMAND ${JAVAC} -nowarn -cp ${LCM_JAR}:${PHYSARUM_JAR}:${PHYSARUM_SPY_JAR} -d ${decode_dir}
            ${CMAKE_CURRENT_SOURCE_DIR}/java/SpyRenderTest.java
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/java/SpyRenderTest.java physarum_spy_jar ${PHYSARUM_SPY_JAR}
    COMMENT "javac: SpyRenderTest")
  add_custom_target(spy_render_test ALL DEPENDS ${decode_dir}/SpyRenderTest.class)
endif()

# snap draws arena walls with the core's arena.h (physarum_core comes through phc).
add_executable(physarum-snap snap.c draw.c)
target_link_libraries(physarum-snap PRIVATE phc PkgConfig::PNG m)

add_subdirectory(web)

add_executable(physarum-keygen keygen.c)
target_link_libraries(physarum-keygen PRIVATE phc)

install(TARGETS physarum-ctl physarum-steer physarum-snap physarum-keygen
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(PROGRAMS physarum-netns DESTINATION ${CMAKE_INSTALL_BINDIR})
# physarum-spy finds the jars of a build tree beside the sources; its installed copy is
# this script with the one line `jar_dir=""` set to the installed jars, relative to the
# script's own directory (so a prefix can move).
if(TARGET physarum_spy_jar)
  set(spy_jar_full ${PHYSARUM_INSTALL_JAVADIR})
  if(NOT IS_ABSOLUTE ${spy_jar_full})
    set(spy_jar_full ${CMAKE_INSTALL_PREFIX}/${spy_jar_full})
  endif()
  file(RELATIVE_PATH spy_jar_dir ${CMAKE_INSTALL_FULL_BINDIR} ${spy_jar_full})
  file(READ ${CMAKE_CURRENT_SOURCE_DIR}/physarum-spy spy_text)
  string(REPLACE "\njar_dir=\"\"\n" "\njar_dir=\"${spy_jar_dir}\"\n" spy_installed "${spy_text}")
  if(spy_installed STREQUAL spy_text)
    message(FATAL_ERROR "clients/physarum-spy: no line jar_dir=\"\" to set for its install")
  endif()
  file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/install/physarum-spy "${spy_installed}")
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS physarum-spy)
  install(PROGRAMS ${CMAKE_CURRENT_BINARY_DIR}/install/physarum-spy
          DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
