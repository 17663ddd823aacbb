# The programs users reach for; each is a real client of the documented protocol.
add_executable(physarum-ctl ctl.c)
target_link_libraries(physarum-ctl PRIVATE physarum_daemon)

add_executable(physarum-steer steer.c)
target_link_libraries(physarum-steer PRIVATE physarum_daemon)
