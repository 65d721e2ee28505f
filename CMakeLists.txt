cmake_minimum_required(VERSION 3.18)
project(xtfc VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(XTFC_BUILD_TESTS "Build the tests" ON)
option(XTFC_BUILD_DRIVERS "Build the problem drivers and tools" ON)
# The whole build, tests included, under AddressSanitizer and UndefinedBehaviorSanitizer
# (README, "Sanitizers"). Any finding ends the program with a non-zero exit.
option(XTFC_SANITIZE "Build with -fsanitize=address,undefined" OFF)
if(XTFC_SANITIZE)
  # -O1, after the build type's -O3: the sanitizers' checks multiply the optimiser's work on
  # Ceres' Jets and Eigen's expressions, and -O1 is what the sanitizers' own documentation uses.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all
                      -fno-omit-frame-pointer -O1)
  add_link_options(-fsanitize=address,undefined)
  # Under ASan Eigen stops trusting malloc's 16-byte alignment and frees through its own offset
  # header, while Debian's libceres, built without ASan, allocates Eigen matrices with plain
  # malloc: freeing one of Ceres' (a GradientChecker result) would then be reported as a heap
  # overflow. Both sides use malloc as it is, which on x86-64 (glibc and ASan's allocator)
  # returns 16-byte aligned blocks.
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
endif()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

find_package(Ceres 2.1 REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(LAPACK REQUIRED)
find_package(Boost 1.71 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(gflags REQUIRED)

add_library(xtfc
  src/c_export.cc
  src/enum_strings.cc
  src/folded_value.cc
  src/lqr.cc
  src/model_io.cc
  src/parameters.cc
  src/problem.cc
  src/sampling.cc
  src/simulation.cc
  src/solver.cc
  src/spline_grid.cc
  src/rollout_costs.cc
  src/training_region.cc
  src/trajectory_optimization.cc
  src/verification.cc
  src/whitening.cc
  src/value_model.cc)
add_library(xtfc::xtfc ALIAS xtfc)
target_include_directories(xtfc
  PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE
    ${CMAKE_CURRENT_SOURCE_DIR})
# LAPACK::LAPACK (OpenBLAS where installed) is linked ahead of the BLAS libraries that Debian's
# libceres names (ATLAS'), so it provides dgemm_, dgeqrf_ and friends to the whole program and
# the linker's default --as-needed drops the others: ATLAS' kernels were measured 3-5x slower.
# No linker option is imposed on users; tests/install_test checks a user's program's bindings.
target_link_libraries(xtfc
  PUBLIC LAPACK::LAPACK Ceres::ceres Eigen3::Eigen Boost::headers
  PRIVATE nlohmann_json::nlohmann_json)
target_compile_options(xtfc PRIVATE -Wall -Wextra)
set_target_properties(xtfc PROPERTIES POSITION_INDEPENDENT_CODE ON)

# The command-line layer (xtfc/cli.h): flags, outputs, saved models, the closed loop and the
# verifier for any problem, the paper's and a user's alike (xtfc::cli::Main).
add_library(xtfc_cli src/cli.cc)
add_library(xtfc::cli ALIAS xtfc_cli)
set_target_properties(xtfc_cli PROPERTIES EXPORT_NAME cli POSITION_INDEPENDENT_CODE ON)
target_link_libraries(xtfc_cli PUBLIC xtfc gflags PRIVATE nlohmann_json::nlohmann_json)
target_compile_options(xtfc_cli PRIVATE -Wall -Wextra)

install(TARGETS xtfc xtfc_cli EXPORT xtfcTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/xtfc DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT xtfcTargets NAMESPACE xtfc:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/xtfc)
configure_package_config_file(tools/xtfcConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/xtfcConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/xtfc)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/xtfcConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES
  ${CMAKE_CURRENT_BINARY_DIR}/xtfcConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/xtfcConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/xtfc)

if(XTFC_BUILD_DRIVERS)
  # The paper's problems and their own flags, for their drivers and the tools that load their
  # models.
  add_library(xtfc_driver STATIC problems/paper_cli.cc)
  target_include_directories(xtfc_driver PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(xtfc_driver PUBLIC xtfc::cli)
  foreach(driver double_integrator nonlinear pendulum detumbling attitude exact6)
    add_executable(xtfc_${driver} problems/${driver}_main.cc)
    target_link_libraries(xtfc_${driver} PRIVATE xtfc_driver)
    install(TARGETS xtfc_${driver} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endforeach()
  foreach(tool eval verify export)
    add_executable(xtfc_${tool} problems/${tool}_main.cc)
    target_link_libraries(xtfc_${tool} PRIVATE xtfc_driver)
    install(TARGETS xtfc_${tool} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endforeach()
  # The chain, written against the installed headers as a user's problem is: one translation
  # unit per length, so that they compile in parallel.
  add_executable(xtfc_chain problems/chain_main.cc)
  foreach(k RANGE 2 5)
    add_library(xtfc_chain${k} OBJECT problems/chain_instance.cc)
    target_compile_definitions(xtfc_chain${k} PRIVATE XTFC_CHAIN_OSCILLATORS=${k})
    target_include_directories(xtfc_chain${k} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    target_link_libraries(xtfc_chain${k} PRIVATE xtfc::cli)
    target_sources(xtfc_chain PRIVATE $<TARGET_OBJECTS:xtfc_chain${k}>)
  endforeach()
  target_include_directories(xtfc_chain PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(xtfc_chain PRIVATE xtfc::cli)
  install(TARGETS xtfc_chain RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  add_executable(xtfc_bench tools/bench_main.cc)
  target_link_libraries(xtfc_bench PRIVATE xtfc_driver)
  add_executable(xtfc_latency tools/latency_main.cc)
  target_link_libraries(xtfc_latency PRIVATE xtfc_driver ${CMAKE_DL_LIBS})
endif()

if(XTFC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
