# libFuzzer targets (cmake -DINSITU_FUZZ=ON -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++).
# The whole build then carries -fsanitize=fuzzer-no-link,address,undefined (top-level
# CMakeLists.txt); each target here links libFuzzer's main. Run one:
#   fuzz_params -max_total_time=60 tests/fuzz/corpus/params       (tools/ci_extra.sh does)
# Seed corpora: tests/fuzz/corpus/<target>/ (read-only inputs; new finds go to a scratch folder).
function(insitu_fuzzer name)
  add_executable(fuzz_${name} fuzz_${name}.c)
  target_link_libraries(fuzz_${name} PRIVATE insitu_internal)
  target_compile_options(fuzz_${name} PRIVATE -Wall -Wextra -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  # a short run of the seed corpus alone, so the targets are exercised by CTest too
  add_test(NAME fuzz.${name}_corpus COMMAND fuzz_${name} -runs=0 ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  set_tests_properties(fuzz.${name}_corpus PROPERTIES TIMEOUT 300)
endfunction()

insitu_fuzzer(params)     # params.c + params_values.c: the INI params parser (inih) and every key's value parser
insitu_fuzzer(colormap)   # colormap.c: ParaView JSON presets (cJSON)

# The replay tool's snapshot readers that parse bytes themselves (Gadget-1, .npy, Enzo
# hierarchy): readers.c is compiled in here, so the fuzz build needs no examples.
insitu_fuzzer(snapshot)
target_sources(fuzz_snapshot PRIVATE ${PROJECT_SOURCE_DIR}/examples/replay/readers.c)
target_include_directories(fuzz_snapshot PRIVATE ${PROJECT_SOURCE_DIR}/examples/replay)
