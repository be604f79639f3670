# --- haustra_security (issue 5: TLS / mTLS / bearer tokens) -------------------------------
# Owned by the security work; the server targets below link haustra::security.
find_package(gRPC CONFIG REQUIRED)
add_library(haustra_security security.cc security.h)
add_library(haustra::security ALIAS haustra_security)
haustra_target_defaults(haustra_security)
target_include_directories(haustra_security PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(haustra_security
  PUBLIC gRPC::grpc++ absl::status absl::statusor absl::strings
  PRIVATE haustra::net)
# --- end haustra_security -------------------------------------------------------------------

# --- haustra_server (issue 4: the streaming reconstruction service) -------------------------
find_package(spdlog REQUIRED)
find_package(JPEG REQUIRED)  # libjpeg-turbo: the integrity check of JPEG frames
find_package(ZLIB REQUIRED)  # crc32: the integrity check of PNG frames
# The service without main(): sessions, worker pool, reactors, limits. Tests link this with a
# fake Reconstructor factory; the binary adds the real pipelines and security.
add_library(haustra_server_lib
  config.cc config.h
  image_header.cc image_header.h
  image_integrity.cc image_integrity.h
  worker_pool.cc worker_pool.h
  load.cc load.h
  cpu_share.cc cpu_share.h
  session.cc session.h
  session_registry.cc session_registry.h
  stream_reactor.cc stream_reactor.h
  service.cc service.h
  server.cc server.h
  warm_up.cc warm_up.h
)
add_library(haustra::server ALIAS haustra_server_lib)
haustra_target_defaults(haustra_server_lib)
target_link_libraries(haustra_server_lib
  PUBLIC haustra::proto haustra::proto_convert haustra::common haustra::security
         gRPC::grpc++ gRPC::grpc++_reflection spdlog::spdlog absl::status absl::statusor
         absl::time absl::strings
  PRIVATE haustra::synth opencv_imgcodecs opencv_imgproc JPEG::JPEG ZLIB::ZLIB)

add_executable(haustra-server main.cc)
haustra_target_defaults(haustra-server)
target_compile_definitions(haustra-server PRIVATE HAUSTRA_VERSION="${PROJECT_VERSION}")
target_link_libraries(haustra-server PRIVATE haustra::server haustra::pipeline CLI11::CLI11 opencv_core)
# --- end haustra_server ---------------------------------------------------------------------
