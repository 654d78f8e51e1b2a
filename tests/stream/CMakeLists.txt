# OpenIGTLink output against a client built from OpenIGTLink's client API (CRC-checked unpack).
sonospine_add_test(test_stream SOURCES test_igtl_server.cpp LIBS sonospine::stream)
if(TARGET sonospine)
  # sonospine scan --igtl-port against the same kind of client, end to end.
  sonospine_add_test(test_scan_igtl SOURCES test_scan_igtl.cpp LIBS sonospine::stream sonospine::io)
  target_compile_definitions(test_scan_igtl PRIVATE SONOSPINE_BIN="$<TARGET_FILE:sonospine>")
  add_dependencies(test_scan_igtl sonospine)
  # sonospine scan --ultrasound igtl://... against a sender on OpenIGTLink's server API, end to end.
  sonospine_add_test(test_scan_ultrasound SOURCES test_scan_ultrasound.cpp LIBS sonospine::scan sonospine::io)
  target_compile_definitions(test_scan_ultrasound PRIVATE SONOSPINE_BIN="$<TARGET_FILE:sonospine>")
  add_dependencies(test_scan_ultrasound sonospine)
endif()
# IgtlClient against a sender written with OpenIGTLink's server API (igtl_test_server.hpp).
sonospine_add_test(test_igtl_client SOURCES test_igtl_client.cpp LIBS sonospine::stream)
