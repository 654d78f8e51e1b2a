#!/usr/bin/env python3
"""Writes the small hand-made seeds of fuzz/corpus/ (the subject YAML and ONNX
seeds are copies of models/). Run from fuzz/: python3 make_seeds.py"""
import gzip
import os
import struct
import zlib

def put(target, name, data):
    os.makedirs(os.path.join("corpus", target), exist_ok=True)
    with open(os.path.join("corpus", target, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())

# QP JSON (sonospine qp).
put("fuzz_qp_json", "box.json", '{"P": [[2, 0], [0, 2]], "q": [-2, -5], "lb": [0, null], "ub": [1, 1e20]}')
put("fuzz_qp_json", "eq_ineq.json",
    '{"P": [[4, 1, 0], [1, 2, 0], [0, 0, 1]], "q": [1, 1, 0], "A_eq": [[1, 1, 1]], "b_eq": [1],'
    ' "A": [[1, -1, 0], [0, 1, 2]], "lA": [null, -1], "uA": [0.5, 3]}')
put("fuzz_qp_json", "infeasible.json", '{"P": [[1]], "q": [0], "A": [[1], [1]], "lA": [2, null], "uA": [null, 1]}')

# Sequence metafile: 2 frames of 4 x 3 pixels, LOCAL data, and a zlib-compressed one.
def seq(compressed):
    w, h, n = 4, 3, 2
    pix = bytes(range(w * h * n))
    data = zlib.compress(pix) if compressed else pix
    hdr = ["ObjectType = Image", "NDims = 3", "BinaryData = True", "BinaryDataByteOrderMSB = False",
           "CompressedData = %s" % ("True" if compressed else "False")]
    if compressed:
        hdr.append("CompressedDataSize = %d" % len(data))
    hdr += ["DimSize = %d %d %d" % (w, h, n), "ElementSpacing = 1 1 1", "Kinds = domain domain list",
            "ElementType = MET_UCHAR", "UltrasoundImageOrientation = MF", "UltrasoundImageType = BRIGHTNESS",
            "ImageToProbeTransform = 0.125 0 0 -40 0 0.125 0 0 0 0 1 0 0 0 0 1"]
    for i in range(n):
        hdr += ["Seq_Frame%04d_ProbeToTrackerTransform = 1 0 0 %d 0 1 0 0 0 0 1 0 0 0 0 1" % (i, i),
                "Seq_Frame%04d_ProbeToTrackerTransformStatus = OK" % i,
                "Seq_Frame%04d_Timestamp = %g" % (i, 0.1 * i),
                "Seq_Frame%04d_ImageStatus = OK" % i]
    hdr.append("ElementDataFile = LOCAL")
    return ("\n".join(hdr) + "\n").encode() + data
put("fuzz_sequence_file", "two_frames.seq.mha", seq(False))
put("fuzz_sequence_file", "two_frames_zlib.seq.mha", seq(True))

# Volumes: first byte even -> NRRD, odd -> MetaImage.
vox = bytes(range(2 * 3 * 4))
nrrd = ("NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 3 4\nencoding: raw\nspace: left-posterior-superior\n"
        "space directions: (1,0,0) (0,1,0) (0,0,1)\nspace origin: (0,0,0)\n\n").encode() + vox
put("fuzz_volume_file", "raw.nrrd", b"\x00" + nrrd)
nrrd_gz = ("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 3 4\nencoding: gzip\nspacings: 0.5 0.5 0.5\n\n").encode() + gzip.compress(vox)
put("fuzz_volume_file", "gzip.nrrd", b"\x00" + nrrd_gz)
mha = ("ObjectType = Image\nNDims = 3\nBinaryData = True\nCompressedData = False\nDimSize = 2 3 4\n"
       "ElementSpacing = 1 1 1\nOffset = 0 0 0\nTransformMatrix = 1 0 0 0 1 0 0 0 1\nElementType = MET_UCHAR\n"
       "ElementDataFile = LOCAL\n").encode() + vox
put("fuzz_volume_file", "raw.mha", b"\x01" + mha)
mhaz = ("ObjectType = Image\nNDims = 3\nBinaryData = True\nCompressedData = True\nCompressedDataSize = %d\n"
        "DimSize = 2 3 4\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n" % len(zlib.compress(vox))).encode() + zlib.compress(vox)
put("fuzz_volume_file", "zlib.mha", b"\x01" + mhaz)

# Demonstration CSV (lfd).
rows = ["t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz"]
for i in range(5):
    t = 0.01 * i
    rows.append("%g,%g,0,0.003,0,0,0,0,0,0,0,%g" % (t, 0.003 * t, 8.0 + 0.1 * i))
put("fuzz_demo_csv", "demo_short.csv", "\n".join(rows) + "\n")

# Impedance schedule, constant (the gmr seeds come from sonospine learn).
kp2 = "[[400, 0], [0, 400]]"; kd2 = "[[40, 0], [0, 40]]"
kp3 = "[[200, 0, 0], [0, 200, 0], [0, 0, 200]]"; kd3 = "[[28, 0, 0], [0, 28, 0], [0, 0, 28]]"
put("fuzz_impedance_json", "constant.json",
    '{"type": "constant", "schedule": {"progress": [0, 1], "kp_position": [%s, %s], "kd_position": [%s, %s],'
    ' "kp_orientation": [%s, %s], "kd_orientation": [%s, %s],'
    ' "damping": {"position": "critical", "orientation": "critical"}}}' % (kp2, kp2, kd2, kd2, kp3, kp3, kd3, kd3))

# Point clouds (first byte: 0 PCD, 1 PLY): the hostile clouds of tests/hardware/hostile_inputs.py
# and one good cloud per encoding; camera poses (first byte: 0 text, 1 matrix file, 3 JSON file).
import sys
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "hardware"))
import hostile_inputs as hi
for name, data, _ in hi.CLOUDS:
    put("fuzz_cloud_file", name, (b"\x01" if name.endswith(".ply") else b"\x00") + data)
pts = [(0.01, -0.02, 0.61), (0.03, 0.04, 0.62), (-0.05, 0.06, 0.63)]
ascii_rows = b"".join(b"%g %g %g\n" % p for p in pts)
put("fuzz_cloud_file", "good_ascii.pcd", b"\x00" + hi.pcd_header(width=3, points=3) + ascii_rows)
put("fuzz_cloud_file", "good_binary.pcd", b"\x00" + hi.pcd_header(width=3, points=3, data="binary") +
    b"".join(struct.pack("<3f", *p) for p in pts))
soa = b"".join(struct.pack("<3f", *[p[k] for p in pts]) for k in range(3))
lzf = bytes([len(soa[:32]) - 1]) + soa[:32] + bytes([len(soa[32:]) - 1]) + soa[32:]
put("fuzz_cloud_file", "good_compressed.pcd", b"\x00" + hi.pcd_header(width=3, points=3, data="binary_compressed") +
    struct.pack("<II", len(lzf), len(soa)) + lzf)
put("fuzz_cloud_file", "good_ascii.ply", b"\x01" + hi.ply_header("ascii", 3, hi.XYZ) + ascii_rows)
put("fuzz_cloud_file", "good_face_first_be.ply", b"\x01" +
    b"ply\nformat binary_big_endian 1.0\nelement face 1\nproperty list uchar int vertex_indices\nelement vertex 3\n"
    b"property double x\nproperty float y\nproperty uchar red\nproperty float z\nend_header\n" +
    struct.pack(">B3i", 3, 0, 1, 2) + b"".join(struct.pack(">dfBf", p[0], p[1], 200, p[2]) for p in pts))
put("fuzz_camera_pose", "good.txt", b"\x00" + hi.POSE.encode())
for i, (pose, _) in enumerate(hi.POSES):
    put("fuzz_camera_pose", "hostile_%d.txt" % i, b"\x00" + pose.encode())
put("fuzz_camera_pose", "matrix.txt", b"\x01" + b"0 1 0 0.334\n1 0 0 0\n0 0 -1 0.75\n0 0 0 1\n")
put("fuzz_camera_pose", "quaternion.json", b"\x03" + b'{"position": [0.334, 0, 0.75], "quaternion_wxyz": [0, 0.7071068, 0.7071068, 0]}')
put("fuzz_camera_pose", "matrix.json", b"\x03" + b'{"matrix": [[0, 1, 0, 0.334], [1, 0, 0, 0], [0, 0, -1, 0.75], [0, 0, 0, 1]]}')
put("fuzz_camera_pose", "far.json", b"\x03" + b'{"matrix": [[1, 0, 0, 1e300], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}')
# Hostile inputs (docs/safety.md, "Hostile inputs: files and command line").
def seq_frames(dims, extra, n, data):
    hdr = ["ObjectType = Image", "NDims = 3", "BinaryData = True", "DimSize = " + dims, "ElementType = MET_UCHAR"] + extra
    for i in range(n):
        hdr += ["Seq_Frame%04d_ProbeToTrackerTransform = 1 0 0 %d 0 1 0 0 0 0 1 0 0 0 0 1" % (i, i),
                "Seq_Frame%04d_ProbeToTrackerTransformStatus = OK" % i,
                "Seq_Frame%04d_Timestamp = %g" % (i, 0.1 * i), "Seq_Frame%04d_ImageStatus = OK" % i]
    hdr.append("ElementDataFile = LOCAL")
    return ("\n".join(hdr) + "\n").encode() + data
# A 1 KB header declaring a 65536 x 65536 frame, no pixel data.
put("fuzz_sequence_file", "huge_frame.seq.mha", seq_frames("65536 65536 1", [], 1, b""))
# zlib data whose Adler-32 is wrong.
z = bytearray(zlib.compress(bytes(range(24))))
z[-1] ^= 0x5a
put("fuzz_sequence_file", "bad_adler.seq.mha", seq_frames("4 3 2", ["CompressedData = True"], 2, bytes(z)))
# A frame count far beyond the data (recovered as a truncation).
put("fuzz_sequence_file", "corrupt_count.seq.mha", seq_frames("4 3 99999999999", [], 2, bytes(range(24))))
# Volumes: an axis of 2^20 voxels, NaN spacing, gzip data with a bad CRC-32.
put("fuzz_volume_file", "line.nrrd", b"\x00" + b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 1 1048576 1\nencoding: raw\n\n" + bytes(64))
put("fuzz_volume_file", "nan_spacing.nrrd", b"\x00" + b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 3 4\nspacings: 1 nan inf\nencoding: raw\n\n" + vox)
g = bytearray(gzip.compress(vox, mtime=0))
g[-8] ^= 0x5a
put("fuzz_volume_file", "bad_crc.nrrd", b"\x00" + b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 3 4\nencoding: gzip\n\n" + bytes(g))
# Impedance gains far above the safe range (positive definite, finite).
kp_stiff = "[[10000, 0], [0, 10000]]"
put("fuzz_impedance_json", "stiff.json",
    '{"type": "constant", "schedule": {"progress": [0, 1], "kp_position": [%s, %s], "kd_position": [%s, %s],'
    ' "kp_orientation": [%s, %s], "kd_orientation": [%s, %s]}}' % (kp_stiff, kp_stiff, kd2, kd2, kp3, kp3, kd3, kd3))
# Raw bytes and control characters in a demonstration.
put("fuzz_demo_csv", "raw_bytes.csv", b"t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz\n0,\x1b[2J\r\xff,0,0,0,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,0,0,0,0,0\n")
