cmake_minimum_required(VERSION 3.16)
project(xtfc_user_example LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)

find_package(xtfc REQUIRED)
add_executable(oscillator oscillator.cc)
target_link_libraries(oscillator PRIVATE xtfc::xtfc)
add_executable(oscillator_driver oscillator_driver.cc)
target_link_libraries(oscillator_driver PRIVATE xtfc::cli)
