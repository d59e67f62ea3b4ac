# A downstream project using kpbev the two CMake ways (run-tests.sh builds both):
#   -DKPBEV_CONSUMER_MODE=find_package      find_package(kpbev) of an installed library
#   -DKPBEV_CONSUMER_MODE=add_subdirectory  add_subdirectory(examples/c) of a checkout
cmake_minimum_required(VERSION 3.16)
project(kpbev_consumer LANGUAGES C)

set(KPBEV_CONSUMER_MODE "find_package" CACHE STRING "find_package or add_subdirectory")
if(KPBEV_CONSUMER_MODE STREQUAL "add_subdirectory")
    add_subdirectory("${CMAKE_CURRENT_SOURCE_DIR}/.." kpbev)
else()
    find_package(kpbev 0.1 REQUIRED)
endif()

foreach(kind static shared)
    if(kind STREQUAL "static")
        set(lib kpbev::kpbev)
    else()
        set(lib kpbev::kpbev_shared)
    endif()
    add_executable(consumer_${kind} "${CMAKE_CURRENT_SOURCE_DIR}/../detect.c")
    target_include_directories(consumer_${kind} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/..")
    target_link_libraries(consumer_${kind} PRIVATE ${lib})
    target_compile_options(consumer_${kind} PRIVATE -Wall -Wextra -Wpedantic -Werror)
    set_target_properties(consumer_${kind} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
endforeach()
