# physarum-web (README "physarum-web"): the Foxglove WebSocket bridge and the page it
# serves. web_proto is everything but the I/O loop, so that the fuzzer and the unit test
# link what the bridge runs.
pkg_check_modules(LWS REQUIRED IMPORTED_TARGET libwebsockets)

add_library(web_proto STATIC wsp.c wch.c wq.c)
target_include_directories(web_proto PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(web_proto PUBLIC phc PkgConfig::CJSON PkgConfig::LWS m)

add_executable(physarum-web web.c wsrv.c wtele.c wcmd.c)
target_link_libraries(physarum-web PRIVATE web_proto Threads::Threads)
# The page of the source tree, for a binary that is not installed (web.c page_dir).
target_compile_definitions(physarum-web PRIVATE
                           PHYSARUM_WEB_PAGE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/page")

install(TARGETS physarum-web RUNTIME DESTINATION bin)
install(DIRECTORY page/ DESTINATION share/physarum/web)
