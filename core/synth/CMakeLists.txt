add_library(haustra_synth
  phantom.cc
  trajectory.cc
  render_sequence.cc
)
add_library(haustra::synth ALIAS haustra_synth)
haustra_target_defaults(haustra_synth)
haustra_core_precompiled_headers(haustra_synth)
target_link_libraries(haustra_synth PUBLIC haustra::common haustra::io PRIVATE opencv_imgcodecs absl::str_format)
