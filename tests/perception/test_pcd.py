import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import CloudFileError
from teletwin.perception.cloud_io import read_cloud, write_cloud


@given(st.integers(0, 50), st.booleans())
@settings(max_examples=25, deadline=None)
def test_pcd_round_trip_any_size(tmp_path_factory, n: int, binary: bool) -> None:
    pts = np.random.default_rng(n).normal(size=(n, 3)).astype(np.float32).astype(np.float64)
    path = write_cloud(tmp_path_factory.mktemp("p") / "a.pcd", pts, binary=binary)
    assert np.array_equal(read_cloud(path).points, pts)  # float32 values survive exactly


def test_reads_a_pcl_style_organised_ascii_pcd_with_extra_fields(tmp_path) -> None:
    text = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n"
        "WIDTH 2\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA ascii\n"
        "1 2 3 0\nnan nan nan 0\n4 5 6 255\n7 8 9 1\n"
    )
    (tmp_path / "o.pcd").write_text(text)
    c = read_cloud(tmp_path / "o.pcd")
    assert c.width == 2 and c.height == 2 and c.points.shape == (4, 3)
    assert np.isnan(c.points[1]).all() and list(c.points[3]) == [7, 8, 9]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\n1 2 3\n",
         "h.pcd:3: SIZE has 2 entries, FIELDS has 3"),
        ("FIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 1\nDATA ascii\n1 2\n", "h.pcd:1: FIELDS"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS two\nDATA ascii\n", "h.pcd:4: POINTS"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n",
         "h.pcd:5: POINTS says 2 but the body has 1"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA binary\n\x00\x00",
         "binary body has 2 bytes"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n",
         "h.pcd:5: binary_compressed body has no size header"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_packed\n",
         "h.pcd:5: DATA 'binary_packed' is not supported; valid: ascii, binary, binary_compressed"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1.5\nPOINTS 1\nDATA ascii\n1 2 3\n",
         "h.pcd:4: WIDTH must be a non-negative integer, got '1.5'"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 2\nPOINTS 3\nDATA ascii\n",
         "h.pcd:6: POINTS 3 is not WIDTH × HEIGHT = 2 × 2"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS -2\nDATA ascii\n",
         "h.pcd:4: POINTS must be a non-negative integer, got '-2'"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n1 a 3\n",
         "h.pcd:7: 'a' is not a number"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n1 2\n",
         "h.pcd:7: row has 2 values, the header declares 3"),
        ("FIELDS x y z x\nSIZE 4 4 4 4\nTYPE F F F F\nPOINTS 0\nDATA ascii\n",
         "h.pcd:1: FIELDS names \\['x'\\] more than once"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 x\nPOINTS 0\nDATA ascii\n",
         "h.pcd:4: COUNT of field 'z' must be a non-negative integer"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 99999999999\nPOINTS 0\nDATA ascii\n",
         "h.pcd:3: field 'z': unsupported TYPE F SIZE 4 COUNT 99999999999"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 3 1\nPOINTS 0\nDATA ascii\n",
         "h.pcd:4: field 'y' must have COUNT 1, got 3"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nVIEWPOINT 0 0 nan 1 0 0 0\nPOINTS 0\nDATA ascii\n",
         "h.pcd:4: VIEWPOINT must be 7 finite numbers"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n", "no DATA line"),
    ],
)  # fmt: skip
def test_malformed_pcd_names_the_line(tmp_path, text: str, message: str) -> None:
    (tmp_path / "h.pcd").write_bytes(text.encode("latin-1"))
    with pytest.raises(CloudFileError, match=message):
        read_cloud(tmp_path / "h.pcd")


def _binary_pcd(n_declared: int, points: np.ndarray) -> bytes:
    head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {n_declared}\nHEIGHT 1\nPOINTS {n_declared}\nDATA binary\n"
    )
    return head.encode() + np.ascontiguousarray(points, "<f4").tobytes()


def test_binary_pcd_whose_header_undercounts_its_body_is_refused(tmp_path) -> None:
    pts = np.random.default_rng(0).normal(size=(3000, 3))
    (tmp_path / "lie.pcd").write_bytes(_binary_pcd(10, pts))
    with pytest.raises(CloudFileError, match=r"lie\.pcd:9: binary body has 36000 bytes \(room "
                       r"for 3000\), POINTS 10 × 12-byte points need 120"):  # fmt: skip
        read_cloud(tmp_path / "lie.pcd")
    (tmp_path / "nl.pcd").write_bytes(_binary_pcd(3000, pts) + b"\n")  # one stray byte is slack
    assert read_cloud(tmp_path / "nl.pcd").points.shape == (3000, 3)


# PCL's cylinder test case (test/sample_consensus/test_sample_consensus_quadric_models.cpp,
# SampleConsensusModelCylinder.RANSAC): 20 points on a cylinder of radius 0.5 about the z
# axis through (-0.5, 1.7), with their normals. The two .pcd files were written by pypcd4 1.5.1,
# whose LZF is liblzf (python-neo-lzf 0.3.5), the library PCL's lzfCompress copies.
DATA = Path(__file__).parent / "data"
PCL_CYLINDER_FIRST = [-0.499902, 2.199701, 0.000008]
PCL_CYLINDER_LAST = [-0.289916, 1.246296, 0.950075]
PCL_NORMAL_FIRST = [0.000098, 1.000098, 0.000008]


def test_reads_liblzf_binary_compressed_pcd_with_normals() -> None:
    c = read_cloud(DATA / "pcl_cylinder_binary_compressed.pcd")
    assert c.points.shape == (20, 3) and c.normals is not None and c.normals.shape == (20, 3)
    assert np.allclose(c.points[0], PCL_CYLINDER_FIRST, atol=1e-7)
    assert np.allclose(c.points[-1], PCL_CYLINDER_LAST, atol=1e-7)
    assert np.allclose(c.normals[0], PCL_NORMAL_FIRST, atol=1e-7)
    # Every point is 0.5 m from the axis (PCL's data is rounded to 1e-6 … 3e-4).
    assert np.allclose(np.hypot(c.points[:, 0] + 0.5, c.points[:, 1] - 1.7), 0.5, atol=3e-4)
    grid = read_cloud(DATA / "plane_grid_binary_compressed.pcd")  # long runs: back-references
    assert grid.points.shape == (192, 3) and np.all(grid.points[:, 2] == 1.0)
    assert np.array_equal(grid.points[13, :2], np.array([0.01, 0.01], dtype=np.float32))
    assert grid.normals is not None and np.all(grid.normals == [0, 0, -1])


def _compressed_pcd(lzf_compress, fields: dict[str, np.ndarray], extra: str = "") -> bytes:
    n = len(next(iter(fields.values())))
    names = " ".join(fields)
    sizes = " ".join(str(a.dtype.itemsize) for a in fields.values())
    types = " ".join("F" if a.dtype.kind == "f" else "U" for a in fields.values())
    raw = b"".join(np.ascontiguousarray(a).tobytes() for a in fields.values())  # field-major
    packed = lzf_compress(raw)
    head = (
        f"VERSION 0.7\nFIELDS {names}\nSIZE {sizes}\nTYPE {types}\n"
        f"COUNT {' '.join(['1'] * len(fields))}\nWIDTH {n}\nHEIGHT 1\n{extra}POINTS {n}\n"
        "DATA binary_compressed\n"
    )
    return head.encode() + struct.pack("<II", len(packed), len(raw)) + packed


@given(n=st.integers(0, 400), seed=st.integers(0, 2**16))
@settings(max_examples=30, deadline=None)
def test_binary_compressed_from_an_independent_encoder(tmp_path_factory, lzf_compress, n, seed):
    rng = np.random.default_rng(seed)
    xyz = np.round(rng.normal(size=(n, 3)), 2).astype("<f4")  # repeats: back-references
    fields = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
              "_": np.zeros(n, "<u1"), "normal_x": np.ones(n, "<f4"),
              "normal_y": np.zeros(n, "<f4"), "normal_z": np.zeros(n, "<f4")}  # fmt: skip
    path = tmp_path_factory.mktemp("c") / "c.pcd"
    path.write_bytes(_compressed_pcd(lzf_compress, fields))
    c = read_cloud(path)
    assert np.array_equal(c.points, xyz.astype(np.float64))
    assert c.normals is not None and np.all(c.normals == [1.0, 0.0, 0.0])


def test_corrupt_binary_compressed_bodies(tmp_path, lzf_compress) -> None:
    xyz = np.tile(np.array([1, 2, 3], dtype=np.float32), (50, 1))
    good = _compressed_pcd(lzf_compress, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]})
    head_end = good.index(b"binary_compressed\n") + len(b"binary_compressed\n")
    body = good[head_end:]
    c_size, u_size = struct.unpack_from("<II", body)
    cases = {
        "cut.pcd": (good[:-3], "says .* compressed bytes, the file has"),
        "size.pcd": (good[:head_end] + struct.pack("<II", c_size, u_size + 4) + body[8:],
                     "says 604 bytes uncompressed, POINTS 50 × 12-byte points need 600"),
        "junk.pcd": (good[:head_end] + body[:8] + bytes([31]) + body[9:],
                     "binary_compressed body is corrupt"),
    }  # fmt: skip
    for name, (data, message) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(CloudFileError, match=rf"{name}:\d+: .*{message}"):
            read_cloud(tmp_path / name)


def test_binary_compressed_with_padding_after_the_stream_reads_as_pcl_does(
    tmp_path, lzf_compress
) -> None:
    # PCL's test captures (table_scene_mug_stereo_textured.pcd: 3,901 bytes) end in padding
    # after the LZF stream; PCL reads them, so must we — and the points are the stream's.
    xyz = np.arange(150, dtype=np.float32).reshape(50, 3)
    good = _compressed_pcd(lzf_compress, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]})
    (tmp_path / "padded.pcd").write_bytes(good + bytes(3901))
    c = read_cloud(tmp_path / "padded.pcd")
    assert np.array_equal(c.points, xyz.astype(np.float64))
