# The kpbev C library for CMake users, and the C/C++ examples and tests built on it.
#
#   As a project:        cmake -S examples/c -B build && cmake --build build && ctest --test-dir build
#   add_subdirectory:    add_subdirectory(path/to/kpbev/examples/c kpbev)
#                        target_link_libraries(app PRIVATE kpbev::kpbev)         # static
#                        target_link_libraries(app PRIVATE kpbev::kpbev_shared)  # shared
#   find_package:        cmake --install build --prefix /opt/kpbev, then
#                        find_package(kpbev 0.1 REQUIRED) with CMAKE_PREFIX_PATH=/opt/kpbev
#   pkg-config:          the install puts lib/pkgconfig/kpbev.pc (the build dir has a copy)
#
# The Rust library is built with `cargo build --release -p kpbev-ffi` in the repository, or
# imported prebuilt from KPBEV_LIB_DIR (a folder with libkpbev_ffi.a and libkpbev_ffi.so).
cmake_minimum_required(VERSION 3.16)

get_filename_component(KPBEV_REPO_ROOT "${CMAKE_CURRENT_LIST_DIR}/../.." ABSOLUTE)

# The version is the workspace's (Cargo.toml [workspace.package]).
file(STRINGS "${KPBEV_REPO_ROOT}/Cargo.toml" _kpbev_version_line REGEX "^version = \"[0-9]+\\.[0-9]+\\.[0-9]+\"" LIMIT_COUNT 1)
string(REGEX REPLACE "^version = \"([0-9.]+)\".*" "\\1" _kpbev_version "${_kpbev_version_line}")
if(NOT _kpbev_version)
    message(FATAL_ERROR "kpbev: no version found in ${KPBEV_REPO_ROOT}/Cargo.toml")
endif()

project(kpbev VERSION ${_kpbev_version} DESCRIPTION "Embeddable radar object detector (KPPillarsBEV family)" LANGUAGES C CXX)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
    set(_kpbev_top_level ON)
else()
    set(_kpbev_top_level OFF)
endif()
option(KPBEV_BUILD_EXAMPLES "Build the examples and tests (default: only when this is the top-level project)" ${_kpbev_top_level})
set(KPBEV_LIB_DIR "" CACHE PATH "Folder with a prebuilt libkpbev_ffi.a and libkpbev_ffi.so; empty: build them with cargo")
set(KPBEV_INCLUDE_DIR "${KPBEV_REPO_ROOT}/include" CACHE PATH "Folder with kpbev.h")
set(KPBEV_CARGO_TARGET_DIR "${KPBEV_REPO_ROOT}/target" CACHE PATH "cargo's target directory (when building with cargo)")
# What `cargo build --release` builds for the library: the C library's package alone by default;
# examples/c/run-tests.sh passes --workspace, the selection scripts/test has built already
# (another selection unifies other features and compiles the dependencies again).
set(KPBEV_CARGO_BUILD_ARGS "-p;kpbev-ffi" CACHE STRING "Package selection of the library's cargo build (a ;-list)")
set(KPBEV_TEST_MODEL "" CACHE FILEPATH "Model file for the tests (ctest); empty: no tests are added")
set(KPBEV_ASTYX_DIR "${KPBEV_REPO_ROOT}/../shared/datasets/astyx-hires2019/radar_6455" CACHE PATH "Astyx radar_6455 folder for the tests")

# ---------------------------------------------------------------------------------------------
# The library: kpbev::kpbev (static) and kpbev::kpbev_shared, both imported files.
if(KPBEV_LIB_DIR)
    set(_kpbev_lib_dir "${KPBEV_LIB_DIR}")
else()
    find_program(KPBEV_CARGO cargo)
    if(NOT KPBEV_CARGO)
        message(FATAL_ERROR "kpbev: cargo not found; install Rust or set KPBEV_LIB_DIR to a prebuilt library")
    endif()
    set(_kpbev_lib_dir "${KPBEV_CARGO_TARGET_DIR}/release")
    # Always run: cargo decides what is out of date (a no-op build takes a fraction of a second).
    add_custom_target(kpbev_cargo_build
        COMMAND ${CMAKE_COMMAND} -E env "CARGO_TARGET_DIR=${KPBEV_CARGO_TARGET_DIR}"
                ${KPBEV_CARGO} build --release ${KPBEV_CARGO_BUILD_ARGS}
        WORKING_DIRECTORY "${KPBEV_REPO_ROOT}"
        BYPRODUCTS "${_kpbev_lib_dir}/libkpbev_ffi.a" "${_kpbev_lib_dir}/libkpbev_ffi.so"
        COMMENT "cargo build --release ${KPBEV_CARGO_BUILD_ARGS}"
        USES_TERMINAL)
endif()
set(KPBEV_STATIC_LIBRARY "${_kpbev_lib_dir}/libkpbev_ffi.a")
set(KPBEV_SHARED_LIBRARY "${_kpbev_lib_dir}/libkpbev_ffi.so")

# What the Rust standard library inside the static library needs (`rustc --print
# native-static-libs`: -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc on Linux).
find_package(Threads REQUIRED)
if(CMAKE_SYSTEM_NAME STREQUAL "Linux")
    set(KPBEV_STATIC_DEPS Threads::Threads m dl rt util gcc_s)
else()
    set(KPBEV_STATIC_DEPS Threads::Threads m ${CMAKE_DL_LIBS})
endif()

add_library(kpbev::kpbev STATIC IMPORTED GLOBAL)
set_target_properties(kpbev::kpbev PROPERTIES
    IMPORTED_LOCATION "${KPBEV_STATIC_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${KPBEV_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES "${KPBEV_STATIC_DEPS}")
add_library(kpbev::kpbev_shared SHARED IMPORTED GLOBAL)
set_target_properties(kpbev::kpbev_shared PROPERTIES
    IMPORTED_LOCATION "${KPBEV_SHARED_LIBRARY}"
    IMPORTED_SONAME "libkpbev_ffi.so"
    INTERFACE_INCLUDE_DIRECTORIES "${KPBEV_INCLUDE_DIR}")
if(TARGET kpbev_cargo_build)
    add_dependencies(kpbev::kpbev kpbev_cargo_build)
    add_dependencies(kpbev::kpbev_shared kpbev_cargo_build)
endif()

# ---------------------------------------------------------------------------------------------
# Install: header, both libraries, kpbevConfig.cmake (find_package) and kpbev.pc (pkg-config).
set(KPBEV_INSTALL_CMAKEDIR "${CMAKE_INSTALL_LIBDIR}/cmake/kpbev")
install(FILES "${KPBEV_INCLUDE_DIR}/kpbev.h" DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")
install(FILES "${KPBEV_STATIC_LIBRARY}" DESTINATION "${CMAKE_INSTALL_LIBDIR}")
install(PROGRAMS "${KPBEV_SHARED_LIBRARY}" DESTINATION "${CMAKE_INSTALL_LIBDIR}")
string(REPLACE ";" " " KPBEV_STATIC_DEPS_STRING "${KPBEV_STATIC_DEPS}")
configure_package_config_file("${CMAKE_CURRENT_LIST_DIR}/cmake/kpbevConfig.cmake.in"
    "${CMAKE_CURRENT_BINARY_DIR}/kpbevConfig.cmake"
    INSTALL_DESTINATION "${KPBEV_INSTALL_CMAKEDIR}"
    PATH_VARS CMAKE_INSTALL_INCLUDEDIR CMAKE_INSTALL_LIBDIR)
# 0.x: a new minor version may break the API, so only the same minor version is compatible.
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/kpbevConfigVersion.cmake"
    VERSION "${PROJECT_VERSION}" COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/kpbevConfig.cmake" "${CMAKE_CURRENT_BINARY_DIR}/kpbevConfigVersion.cmake"
    DESTINATION "${KPBEV_INSTALL_CMAKEDIR}")
configure_file("${CMAKE_CURRENT_LIST_DIR}/kpbev.pc.in" "${CMAKE_CURRENT_BINARY_DIR}/kpbev.pc" @ONLY)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/kpbev.pc" DESTINATION "${CMAKE_INSTALL_LIBDIR}/pkgconfig")

# ---------------------------------------------------------------------------------------------
# Examples and tests, each against the static and the shared library.
if(KPBEV_BUILD_EXAMPLES)
    set(KPBEV_WARNINGS -Wall -Wextra -Wpedantic -Werror)
    function(kpbev_example name source lib)
        add_executable(${name} ${source})
        target_link_libraries(${name} PRIVATE ${lib})
        target_compile_options(${name} PRIVATE ${KPBEV_WARNINGS})
        target_include_directories(${name} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
        if(source MATCHES "\\.cpp$")
            set_target_properties(${name} PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
        else()
            set_target_properties(${name} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
            target_link_libraries(${name} PRIVATE m)
        endif()
    endfunction()

    if(KPBEV_TEST_MODEL)
        enable_testing()
    endif()
    set(_kpbev_wrap "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc,--wrap=free,--wrap=posix_memalign,--wrap=aligned_alloc,--wrap=memalign")
    foreach(kind static shared)
        if(kind STREQUAL "static")
            set(lib kpbev::kpbev)
            set(sfx "")
        else()
            set(lib kpbev::kpbev_shared)
            set(sfx "_shared")
        endif()
        kpbev_example(detect${sfx} detect.c ${lib})
        kpbev_example(detect_cpp${sfx} detect.cpp ${lib})
        kpbev_example(bench${sfx} bench.c ${lib})
        kpbev_example(test_status${sfx} test_status.c ${lib})
        kpbev_example(test_noalloc${sfx} test_noalloc.c ${lib})
        kpbev_example(soak${sfx} soak.c ${lib})
        if(kind STREQUAL "static")
            # Every malloc & co. of the library's objects goes to test_noalloc's counters.
            target_link_options(test_noalloc PRIVATE "${_kpbev_wrap}")
        else()
            # The program's own malloc & co. interpose the shared library's.
            target_compile_definitions(test_noalloc_shared PRIVATE KPBEV_NOALLOC_INTERPOSE)
        endif()

        if(KPBEV_TEST_MODEL)
            add_test(NAME detect${sfx} COMMAND detect${sfx} "${KPBEV_TEST_MODEL}" "${KPBEV_ASTYX_DIR}" 0 5)
            add_test(NAME detect_cpp${sfx} COMMAND detect_cpp${sfx} "${KPBEV_TEST_MODEL}" "${KPBEV_ASTYX_DIR}" 0 5)
            add_test(NAME bench${sfx} COMMAND bench${sfx} "${KPBEV_TEST_MODEL}" "${KPBEV_ASTYX_DIR}" 10)
            add_test(NAME bench_worst_case${sfx} COMMAND bench${sfx} "${KPBEV_TEST_MODEL}" "${KPBEV_ASTYX_DIR}" 1 0 --worst-case)
            add_test(NAME detect_wgpu${sfx} COMMAND detect${sfx} "${KPBEV_TEST_MODEL}" "${KPBEV_ASTYX_DIR}" 0 5 wgpu)
            add_test(NAME test_status${sfx} COMMAND test_status${sfx} "${KPBEV_TEST_MODEL}")
            # No adapter can exist on a backend this build lacks: the unavailable path.
            set_tests_properties(test_status${sfx} PROPERTIES ENVIRONMENT "WGPU_BACKEND=gl")
            add_test(NAME test_noalloc${sfx} COMMAND test_noalloc${sfx} "${KPBEV_TEST_MODEL}" "${KPBEV_ASTYX_DIR}")
        endif()
    endforeach()
endif()
