# Turns each GLSL file (and gl/gpu_layout.h, the defines C and GLSL share) into a C string in the build folder (run by add_custom_command).
# Inputs: OUT (the .c file), SOURCES (|-separated list of .glsl files).
string(REPLACE "|" ";" SOURCES "${SOURCES}")
set(text "/* Generated from the .glsl files in shaders/ by cmake/embed_shaders.cmake. Do not edit. */\n")
foreach(src IN LISTS SOURCES)
  get_filename_component(name "${src}" NAME_WE)
  file(READ "${src}" hex HEX)
  string(REGEX REPLACE "([0-9a-f][0-9a-f])" "0x\\1," hex "${hex}")
  string(APPEND text "const char insitu__shader_${name}[] = {${hex}0x00};\n")
endforeach()
file(WRITE "${OUT}" "${text}")
