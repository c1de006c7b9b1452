# A tiny program built against an installed insitu, as a simulation's own build would:
#   cmake -S tests/api/install/consumer -B consumer-build -DCMAKE_PREFIX_PATH=/where/insitu/is
# The built program finds libinsitu.so through CMake's build RPATH; the installed one
# (cmake --install) through the install RPATH that CMAKE_INSTALL_RPATH_USE_LINK_PATH adds:
# the folders of the libraries it links outside the system's (README "Linking insitu").
cmake_minimum_required(VERSION 3.18)
project(insitu_consumer LANGUAGES C)
set(CMAKE_INSTALL_RPATH_USE_LINK_PATH TRUE)

find_package(insitu REQUIRED)
message(STATUS "insitu ${insitu_VERSION} from ${insitu_DIR}")

add_executable(consumer main.c)
set_target_properties(consumer PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(consumer PRIVATE -Wall -Wextra -Werror)
target_link_libraries(consumer PRIVATE insitu::insitu)
install(TARGETS consumer RUNTIME DESTINATION bin)
