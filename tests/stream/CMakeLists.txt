# OpenIGTLink output against a client built from OpenIGTLink's client API (CRC-checked unpack).
sonospine_add_test(test_stream SOURCES test_igtl_server.cpp LIBS sonospine::stream)
