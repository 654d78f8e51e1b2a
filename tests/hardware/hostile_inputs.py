#!/usr/bin/env python3
"""Hostile point clouds, camera poses and emulator arguments, each with the
message its refusal must contain. check_hostile_inputs.py runs them through
the programs; fuzz/make_seeds.py takes the clouds as fuzz seeds."""
import struct

POSE = "0.334,0,0.75,0,0.7071068,0.7071068,0"

def pcd_header(fields="x y z", size="4 4 4", type_="F F F", count="1 1 1", width=1, height=1, points=1, data="ascii"):
    return ("# .PCD v0.7\nVERSION 0.7\nFIELDS %s\nSIZE %s\nTYPE %s\nCOUNT %s\nWIDTH %d\nHEIGHT %d\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA %s\n" % (fields, size, type_, count, width, height, points, data)).encode()

def ply_header(fmt, vertices, props):
    lines = ["ply", "format %s 1.0" % fmt, "element vertex %d" % vertices] + ["property " + p for p in props] + ["end_header"]
    return ("\n".join(lines) + "\n").encode()

XYZ = ["float x", "float y", "float z"]

# (file name, bytes, regular expression the error message must match)
CLOUDS = [
    # binary_compressed with zero compressed and uncompressed sizes (PCL: SIGSEGV).
    ("compressed_zero_sizes.pcd", pcd_header(data="binary_compressed") + b"\0" * 8,
     r"DATA binary_compressed: compressed size 0, uncompressed size 0 \(expected a compressed size from 1"),
    # WIDTH x HEIGHT overflowing 32 bits with POINTS 0 (PCL: SIGSEGV).
    ("width_height_overflow.pcd", pcd_header(width=65536, height=65536, points=0, data="binary"),
     r"line 11: WIDTH x HEIGHT \(65536 x 65536\) must equal POINTS \(0\)"),
    # x as a list property (PCL's PLY reader: SIGABRT).
    ("list_x.ply", ply_header("ascii", 1, ["list uint float x", "float y", "float z"]) + b"2 0.1 0.2 0 0.8\n",
     r"line 3: vertex property x is a list \(expected a scalar float or double\)"),
    # POINTS far beyond the bytes present (PCL: 1.3 GB allocated before the error).
    ("points_lie_binary.pcd", pcd_header(width=5000000, points=5000000, data="binary") + struct.pack("<3f", 0.1, 0.2, 0.8),
     r"DATA binary: POINTS 5000000 of 12 bytes need 60000000 bytes, the file has 12 after the header"),
    ("points_lie_ascii.pcd", pcd_header(width=5000000, points=5000000) + b"0.1 0.2 0.8\n",
     r"DATA ascii: POINTS 5000000 of 3 values need at least 29999999 bytes, the file has 12"),
    ("vertices_lie.ply", ply_header("binary_little_endian", 5000000, XYZ) + struct.pack("<3f", 0.1, 0.2, 0.8),
     r"element vertex 5000000: the elements up to the vertices need at least 60000000 bytes, the file has 12"),
    ("huge_count.pcd", pcd_header(fields="x y z d", size="4 4 4 4", type_="F F F F", count="1 1 1 4000", width=1000,
                                  points=1000, data="binary") + b"\0" * 64,
     r"POINTS 1000 of 16012 bytes need 16012000 bytes, the file has 64"),
    ("count_too_large.pcd", pcd_header(fields="x y z d", size="4 4 4 4", type_="F F F F", count="1 1 1 2000000000"),
     r"COUNT '2000000000' of field d \(expected 1 to 4096\)"),
    ("compressed_size_lie.pcd", pcd_header(data="binary_compressed") + struct.pack("<II", 4, 4000000000) + b"\x01\x02\x03\x04",
     r"compressed size 4, uncompressed size 4000000000 \(expected 12 uncompressed bytes"),
    ("compressed_corrupt.pcd", pcd_header(data="binary_compressed") + struct.pack("<II", 2, 12) + b"\x40\x05",
     r"the compressed data is corrupt"),
    ("list_length_lie.ply", ply_header("binary_little_endian", 1, XYZ + ["list uint float n"]) +
     struct.pack("<3fI", 0.1, 0.2, 0.8, 4000000000),
     r"list property n has length 4000000000"),
    ("uint8_xyz.pcd", pcd_header(size="1 1 1", type_="U U U") + b"1 2 3\n",
     r"x is TYPE U SIZE 1 \(expected a float or double coordinate in metres\)"),
    ("int_xyz.ply", ply_header("ascii", 1, ["int x", "int y", "int z"]) + b"1 2 3\n",
     r"vertex property x is an integer \(expected a float or double coordinate in metres\)"),
    ("bad_keyword.pcd", b"VERSION 0.7\n\x1b[31mFIELDS\x07 x y z\n",
     r"line 2: not a PCD point cloud: '\?\[31mFIELDS\?' is not a PCD header keyword"),
    ("no_vertex.ply", b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n",
     r"vertex: element missing"),
    ("truncated.ply", ply_header("ascii", 3, XYZ) + b"0.100 0.200 0.800\n" * 2,
     r"line 10: the data ends early"),
]

# Camera poses: (value of --camera-pose, regular expression).
POSES = [
    ("1e308,0,0.75,0,0.7071068,0.7071068,0", r"position 1e\+308,0,0.75 m is not within 10 m of the robot base"),
    ("0.3,0,11,0,0.7071068,0.7071068,0", r"position 0.3,0,11 m is not within 10 m"),
    ("0.3,0,0.7,0,nan,0.7071068,0", r"'nan' is not a finite number"),
    ("0.3,0,0.7,1e300,1e300,0,0", r"the quaternion \(qw,qx,qy,qz\) must have unit length"),
]

# Emulator arguments: (program key, arguments, regular expression); exit 2 with CLI11's message,
# as the sonospine tool gives for its own options.
EMULATOR_ARGS = [
    ("xarm", ["--command-port", "abc"], r"--command-port: Value abc not in range 0 to 65535"),
    ("xarm", ["--command-port", "70000"], r"--command-port: Value 70000 not in range 0 to 65535"),
    ("xarm", ["--realtime-port", "-1"], r"--realtime-port: Value -1 not in range 0 to 65535"),
    ("xarm", ["--develop-port"], r"--develop-port"),
    ("xarm", ["--run"], r"--run needs a command"),
    ("xarm", ["--bind", "a\x01b"], r"--bind: expected an IPv4 address such as 127.0.0.1"),
    ("ft300", ["--wrench", "a,b,c,d,e,f"], r"Could not convert: --wrench = a,b,c,d,e,f"),
    ("ft300", ["--wrench", "1,2,3"], r"--wrench: At least 6 required but received 3"),
    ("ft300", ["--wrench", "1,2,3,4,5,nan"], r"--wrench: component 6 is nan, expected a number from -32.7 to 32.7 N m"),
    ("ft300", ["--wrench", "1000,0,0,0,0,0"], r"--wrench: component 1 is 1000, expected a number from -327 to 327 N"),
]
