# Fuzz targets for the parsers of untrusted bytes: plan, model, command messages, CAN decode.
#  - LANCIO_FUZZ=ON with clang (preset `fuzz`): libFuzzer executables <name>_fuzz, with ASan + UBSan, over an
#    instrumented copy of lancio::common. `make fuzz` runs each for FUZZ_SECONDS (default 30).
#  - Otherwise (GCC, the default build): <name>_fuzz_replay executables that replay the committed seed corpora
#    (tests/fuzz/corpus/<name>/) as ctest tests, so the targets and their invariants never rot.
option(LANCIO_FUZZ "Build libFuzzer targets (needs clang)" OFF)

set(_lancio_fuzz_targets plan model command can_decode)
set(_lancio_fuzz_corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus)

# The sources of lancio::common, to build an instrumented copy (coverage feedback needs it).
get_target_property(_common_sources lancio_common SOURCES)
get_target_property(_common_dir lancio_common SOURCE_DIR)
set(_common_abs)
foreach(_s ${_common_sources})
  if(IS_ABSOLUTE "${_s}")
    list(APPEND _common_abs "${_s}")
  else()
    list(APPEND _common_abs "${_common_dir}/${_s}")
  endif()
endforeach()
list(REMOVE_DUPLICATES _common_abs)

if(LANCIO_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "LANCIO_FUZZ needs clang (libFuzzer): use the `fuzz` preset or -DCMAKE_CXX_COMPILER=clang++")
  endif()
  set(_fuzz_flags -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_library(lancio_common_fuzz STATIC ${_common_abs})
  target_include_directories(lancio_common_fuzz PUBLIC ${PROJECT_SOURCE_DIR}/common/include)
  target_link_libraries(lancio_common_fuzz PUBLIC Eigen3::Eigen)
  target_compile_options(lancio_common_fuzz PRIVATE ${_fuzz_flags})
  add_custom_target(lancio_fuzz_all)
  foreach(_t ${_lancio_fuzz_targets})
    add_executable(${_t}_fuzz ${_t}_fuzz.cpp)
    target_compile_options(${_t}_fuzz PRIVATE ${_fuzz_flags})
    target_link_options(${_t}_fuzz PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(${_t}_fuzz PRIVATE lancio_common_fuzz)
    add_dependencies(lancio_fuzz_all ${_t}_fuzz)
    # ctest: the seeds only (-runs=0), quick; `make fuzz` does the timed runs.
    add_test(NAME fuzz.${_t}.seeds COMMAND ${_t}_fuzz -runs=0 ${_lancio_fuzz_corpus}/${_t})
    set_tests_properties(fuzz.${_t}.seeds PROPERTIES LABELS fuzz)
  endforeach()
else()
  foreach(_t ${_lancio_fuzz_targets})
    add_executable(${_t}_fuzz_replay ${_t}_fuzz.cpp replay_main.cpp)
    target_link_libraries(${_t}_fuzz_replay PRIVATE lancio::common)
    add_test(NAME fuzz.${_t}.replay COMMAND ${_t}_fuzz_replay ${_lancio_fuzz_corpus}/${_t})
    set_tests_properties(fuzz.${_t}.replay PROPERTIES LABELS fuzz)
  endforeach()
endif()

# Regenerates the seed corpora (not built by default): `cmake --build B --target lancio_fuzz_seeds` then
# `B/tests/fuzz/lancio_fuzz_seeds tests/fuzz/corpus`.
add_executable(lancio_fuzz_seeds EXCLUDE_FROM_ALL make_seeds.cpp)
target_link_libraries(lancio_fuzz_seeds PRIVATE $<IF:$<BOOL:${LANCIO_FUZZ}>,lancio_common_fuzz,lancio::common>)
if(LANCIO_FUZZ)
  target_link_options(lancio_fuzz_seeds PRIVATE -fsanitize=address,undefined)
endif()
