"""Reduce a foreign arm's STL meshes to their convex hulls (how this corpus was made).

    python reduce_meshes.py IN.stl OUT.stl

The convex hull contains the original mesh, so a collision model built on it is conservative
(never smaller than the vendor's) and a capsule that contains the hull's vertices contains
every vertex of the original. Binary STL in, binary STL out; needs numpy and scipy.
"""

from __future__ import annotations

import struct
import sys

import numpy as np
from scipy.spatial import ConvexHull


def read_stl(path: str) -> np.ndarray:
    """Triangles of an ASCII or binary STL file, shape (T, 3, 3)."""
    data = open(path, "rb").read()
    if data[:5] == b"solid" and b"facet" in data[:512]:
        verts = [
            [float(x) for x in line.split()[1:4]]
            for line in data.decode("ascii", "replace").splitlines()
            if line.strip().startswith("vertex")
        ]
        return np.asarray(verts, dtype=float).reshape(-1, 3, 3)
    (n,) = struct.unpack_from("<I", data, 80)
    # records of 50 bytes: normal and 3 vertices (12 float32), 2 attribute bytes
    raw = np.frombuffer(data[84 : 84 + 50 * n], dtype=np.uint8).reshape(n, 50)
    floats = raw[:, :48].copy().view("<f4").reshape(n, 12)
    return floats[:, 3:].astype(float).reshape(n, 3, 3)


def write_stl(path: str, tris: np.ndarray) -> None:
    """Write triangles (T, 3, 3) as binary STL with their normals."""
    tris = np.asarray(tris, dtype=float)
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    with open(path, "wb") as f:
        f.write(b"convex hull written by pinavoid tests/data/foreign/reduce_meshes.py".ljust(80))
        f.write(struct.pack("<I", len(tris)))
        for nrm, t in zip(normals, tris, strict=True):
            f.write(struct.pack("<12f", *nrm, *t.reshape(-1)))
            f.write(b"\0\0")


def convex_hull(tris: np.ndarray) -> np.ndarray:
    """Outward-oriented triangles of the convex hull of the mesh's vertices."""
    pts = np.unique(tris.reshape(-1, 3), axis=0)
    hull = ConvexHull(pts)
    out = pts[hull.simplices]
    centre = pts[hull.vertices].mean(axis=0)
    nrm = np.cross(out[:, 1] - out[:, 0], out[:, 2] - out[:, 0])
    flip = np.einsum("ij,ij->i", nrm, out[:, 0] - centre) < 0
    out[flip] = out[flip][:, ::-1]
    return out


if __name__ == "__main__":
    src, dst = sys.argv[1], sys.argv[2]
    tris = read_stl(src)
    hull = convex_hull(tris)
    write_stl(dst, hull)
    print(f"{src}: {len(tris)} triangles -> {dst}: {len(hull)} hull triangles")
