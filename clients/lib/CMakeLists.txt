# phc: the client library (phc.h). Clients link it, and physarum_msgs and physarum_core
# through it; none links the daemon's own code.
add_library(phc STATIC phc_keys.c phc_link.c phc_req.c phc_lcm.c phc_text.c phc_udpm.c
            phc_log.c)
target_include_directories(phc PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(phc PUBLIC physarum_msgs physarum_core PkgConfig::ZMQ PkgConfig::MSGPACK
                      PkgConfig::LCM PkgConfig::CJSON m)
# With PHYSARUM_FUZZ it is instrumented for coverage like everything else (top-level
# CMakeLists.txt), so the fuzz_lcm_* targets are guided by the code they reach.
