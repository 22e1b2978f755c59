#!/usr/bin/env python3
"""Writes the seed corpora in fuzz/corpus/<target>/: a handful of tiny valid and invalid inputs per fuzz target,
all made up here. The files are committed; run this again only to change them (python3 fuzz/make_seed_corpus.py)."""
import math
import os
import shutil
import struct

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus")


def npy(descr, shape, data, fortran=False, major=1):
    """A .npy file: the header dict padded like numpy's, then data (bytes)."""
    shape_text = "(" + ", ".join(str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"
    header = "{'descr': '%s', 'fortran_order': %s, 'shape': %s, }" % (descr, "True" if fortran else "False", shape_text)
    width = 2 if major == 1 else 4
    unpadded = 6 + 2 + width + len(header) + 1
    header += " " * ((64 - unpadded % 64) % 64) + "\n"
    length = struct.pack("<H" if width == 2 else "<I", len(header))
    return b"\x93NUMPY" + bytes([major, 0]) + length + header.encode() + data


def f8(values):
    return struct.pack("<%dd" % len(values), *values)


def f4(values):
    return struct.pack("<%df" % len(values), *values)


def skin_txt(transforms, weights, homogeneous=True):
    """transforms[j][p]: 12 numbers (row-major 3x4); weights[i]: list of (j, w)."""
    out = "#" * 20 + "\n# made up\n" + "#" * 20 + "\n"
    for j, frames in enumerate(transforms):
        out += "*BONEANIMATION, BONEINDEX=%d, NFRAMES=%d\n" % (j, len(frames))
        for p, t in enumerate(frames):
            out += str(p) + " " + " ".join(repr(x) for x in t) + (" 0 0 0 1" if homogeneous else "") + "\n"
    out += "*VERTEXWEIGHTS, NVERTICES=%d  #(vtx0Based bone0 w0 bone1 w1 ... )\n" % len(weights)
    for i, pairs in enumerate(weights):
        out += str(i) + " " + "".join(" %d %r" % (j, w) for j, w in pairs) + "\n"
    return out.encode()


IDENTITY = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0]
SHIFT = [1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, -0.25]


def fit_input(H, P, N, flags, faces, rest, poses, extra=b"", refine=0):
    """Bytes that fuzz_fit.cpp decodes into this animation (coordinates: signed byte / 16, or rest + signed byte /
    256 with flag 16)."""

    def sbyte(x):
        return int(round(x)) & 0xFF

    out = bytes([(H - 1) % 4, (P - 1) % 3, (N - 1) % 20, flags, len(faces), refine])
    out += bytes((k & 0xFF) if flags & 32 else k % N for f in faces for k in f)
    out += bytes(sbyte(16 * c) for v in rest for c in v)
    for pose in poses:
        if flags & 16:
            out += bytes(sbyte(256 * (c - r)) for v, rv in zip(pose, rest) for c, r in zip(v, rv))
        else:
            out += bytes(sbyte(16 * c) for v in pose for c in v)
    return out + extra


def cube():
    rest = [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return rest, faces


def rotate_z(points, angle, shift=(0, 0, 0)):
    c, s = math.cos(angle), math.sin(angle)
    return [(c * x - s * y + shift[0], s * x + c * y + shift[1], z + shift[2]) for x, y, z in points]


def bend(points, angle):
    """Points with z > 0 rotated about the x axis: a two-bone bend."""
    c, s = math.cos(angle), math.sin(angle)
    return [(x, c * y - s * z, s * y + c * z) if z > 0 else (x, y, z) for x, y, z in points]


def corpora():
    rest, faces = cube()
    tube = [(math.cos(a) * 0.5, math.sin(a) * 0.5, z) for z in (-1.5, -0.5, 0.5, 1.5) for a in (0, 2.1, 4.2)]
    tube_faces = []
    for ring in range(3):
        for k in range(3):
            a, b = 3 * ring + k, 3 * ring + (k + 1) % 3
            tube_faces += [(a, b, b + 3), (a, b + 3, a + 3)]
    return {
        "obj": {
            "triangle.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "quad_slashes.obj": b"# a quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n"
            b"f 1/1/1 2/1/1 3//1 4/1\n",
            "negative_crlf.obj": b"o thing\r\nv -1e-3 +2.5 3E2 1\r\nv 1 0 0\r\nv 0 1 0\r\nf -3 -2 -1\r\ns off\r\n",
            "forward_ref.obj": b"f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n",
            "points.obj": b"v 1 2 3\nv 4 5 6 0.1 0.2 0.3\n",
            "bad_zero_index.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
            "bad_range.obj": b"v 0 0 0\nf 1 2 99999999999\n",
            "bad_number.obj": b"v 0 0 abc\n",
            "bad_nan.obj": b"v 0 nan 0\n",
            "bad_binary.obj": b"v 0 0 0\x00\n",
            "bad_short_face.obj": b"v 0 0 0\nv 1 0 0\nf 1 2\n",
            "empty.obj": b"",
        },
        "npy": {
            "f8_2x3.npy": npy("<f8", (2, 3), f8([1, 2, 3, 4, 5, 6])),
            "f4_fortran_3x2.npy": npy("<f4", (3, 2), f4([1, 2, 3, 4, 5, 6]), fortran=True),
            "f8_fortran_2x2x2.npy": npy("<f8", (2, 2, 2), f8(range(8)), fortran=True),
            "v2_vector.npy": npy("<f8", (3,), f8([0.5, -1, 2]), major=2),
            "scalar.npy": npy("<f8", (), f8([7])),
            "empty_0x3.npy": npy("<f8", (0, 3), b""),
            "bad_magic.npy": b"\x93NUMPZ\x01\x00\x10\x00{}",
            "bad_truncated.npy": npy("<f8", (4, 4), f8([1, 2, 3])),
            "bad_dtype.npy": npy("<i4", (2,), struct.pack("<2i", 1, 2)),
            "bad_header.npy": b"\x93NUMPY\x01\x00\x20\x00{'descr': '<f8', 'shape': (1,)}    \n" + f8([1]),
            "bad_version.npy": b"\x93NUMPY\x07\x00\x00\x00",
        },
        "dmat": {
            "2x3.dmat": b"2 3\n1\n2\n3\n4\n5\n6\n",
            "crlf.dmat": b"3 1\r\n0.5 -2e3\t+7\r\n",
            "empty.dmat": b"0 0\n",
            "columns_only.dmat": b"5 0\n",
            "two_handles.Tmat": b"1 0 0\n0 1 0\n0 0 1\n7 8 9\n0 1 2\n10 11 12\n20 21 22\n30 31 32\n",
            "bad_header.dmat": b"2 x\n1 2\n",
            "bad_count.dmat": b"2 2\n1 2 3\n",
            "bad_short.dmat": b"2000000000 2000000000\n1 2 3\n",
            "bad_number.Tmat": b"1 0 0\n0 1 0\n0 0 1\n0 0 zero\n",
        },
        "skin_txt": {
            "two_handles.txt": skin_txt([[IDENTITY, SHIFT], [SHIFT, IDENTITY]], [[(0, 1.0)], [(0, 0.25), (1, 0.75)], []]),
            "thirteen_numbers.txt": skin_txt([[IDENTITY]], [[(0, 1.0)], [(0, 1.0)]], homogeneous=False),
            "objfilename.txt": b"*OBJFILENAME\nrest.obj\n" + skin_txt([[IDENTITY]], [[(0, 1.0)]]),
            "no_vertices.txt": skin_txt([[IDENTITY, IDENTITY]], []),
            "bad_duplicate_bone.txt": skin_txt([[IDENTITY], [IDENTITY]], [[(0, 1.0)]]).replace(
                b"BONEINDEX=1", b"BONEINDEX=0"),
            "bad_nframes.txt": skin_txt([[IDENTITY, IDENTITY], [IDENTITY]], [[(0, 1.0)]]),
            "bad_vertex_range.txt": skin_txt([[IDENTITY]], [[(0, 1.0)]]).replace(b"\n0  0 1.0", b"\n5  0 1.0"),
            "bad_no_weights.txt": b"*BONEANIMATION, BONEINDEX=0, NFRAMES=1\n0 " + b"1 0 0 0 0 1 0 0 0 0 1 0\n",
            "bad_section.txt": b"*SOMETHING\n",
        },
        "fit": {
            # A cube turning about z (H=1 fits it exactly), and bending in two halves (H=2).
            "cube_rigid.bin": fit_input(1, 2, 8, 0, faces, rest, [rotate_z(rest, 0.3), rotate_z(rest, 0.6, (1, 0, 0))]),
            "cube_bend.bin": fit_input(2, 3, 8, 0, faces, rest, [bend(rest, a) for a in (0.2, 0.4, 0.6)]),
            "cube_bend_small.bin": fit_input(2, 2, 8, 16 | 8, faces, rest, [bend(rest, a) for a in (0.1, 0.2)]),
            # A 12-vertex tube bending in the middle: H=3 and H=4, with the normal term off, no extrapolation.
            "tube_h3.bin": fit_input(3, 3, 12, 0, tube_faces, tube, [bend(tube, a) for a in (0.3, 0.6, 0.9)]),
            "tube_h4_options.bin": fit_input(4, 2, 12, 1 | 4 | 64, tube_faces, tube, [bend(tube, a) for a in (0.3, 0.7)]),
            # With the refinement: 2 passes, rigid with at most 2 influences; 4 passes, smooth, the rest pose solved
            # for and Step 2's coarse phase; 1 pass with at most one influence; rigid with no passes (a known
            # finding, see fuzz_fit.cpp).
            "tube_rigid_k2.bin": fit_input(3, 3, 12, 0, tube_faces, tube, [bend(tube, a) for a in (0.3, 0.6, 0.9)],
                                           refine=2 | 4 | (2 << 4)),
            "tube_smooth_rest.bin": fit_input(2, 2, 12, 0, tube_faces, tube, [bend(tube, a) for a in (0.4, 0.8)],
                                              refine=3 | 8 | 64 | 128),
            "cube_k1.bin": fit_input(2, 2, 8, 0, faces, rest, [bend(rest, a) for a in (0.2, 0.4)], refine=1 | (1 << 4)),
            "refine_off_rigid.bin": fit_input(2, 1, 8, 0, faces, rest, [bend(rest, 0.3)], refine=4),
            # A point cloud (no faces), a static animation, and degenerate or invalid inputs.
            "point_cloud.bin": fit_input(2, 2, 12, 0, [], tube, [bend(tube, 0.4), bend(tube, 0.8)]),
            "static.bin": fit_input(2, 1, 8, 0, faces, rest, [rest]),
            "all_zero.bin": bytes(16),
            "bad_face_range.bin": fit_input(1, 1, 8, 32, [(0, 1, 100)], rest, [rest]),
            "bad_nan.bin": fit_input(1, 1, 8, 128, faces, rest, [rest], extra=bytes([5])),
            "bad_handles.bin": fit_input(4, 1, 3, 0, [(0, 1, 2)], rest[:3], [rest[:3]]),
        },
    }


def main():
    for target, files in corpora().items():
        folder = os.path.join(ROOT, target)
        shutil.rmtree(folder, ignore_errors=True)
        os.makedirs(folder)
        for name, data in files.items():
            with open(os.path.join(folder, name), "wb") as f:
                f.write(data)
        print("%-9s %2d files" % (target, len(files)))


if __name__ == "__main__":
    main()
