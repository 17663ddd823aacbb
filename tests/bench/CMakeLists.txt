# Benchmarks are programs that print figures; they are built, never run by ctest.
add_executable(core_bench core_bench.c)
target_link_libraries(core_bench PRIVATE physarum_core)

add_executable(rtt_bench rtt_bench.c)
target_link_libraries(rtt_bench PRIVATE phc PkgConfig::ZMQ PkgConfig::MSGPACK Threads::Threads)

# What persistence costs: the loop's stall per snapshot, sizes, recovery time.
add_executable(persist_bench persist_bench.c)
target_link_libraries(persist_bench PRIVATE physarum_daemon)
