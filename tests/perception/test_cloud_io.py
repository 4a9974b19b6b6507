import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import CloudFileError
from teletwin.perception.cloud_io import read_cloud, write_cloud

FORMATS = [("pcd", True), ("pcd", False), ("ply", True), ("ply", False), ("xyz", False),
           ("npy", True)]  # fmt: skip


@pytest.mark.parametrize(("fmt", "binary"), FORMATS)
def test_round_trip(tmp_path, fmt: str, binary: bool) -> None:
    pts = np.random.default_rng(0).uniform(-2, 2, (257, 3))
    path = write_cloud(tmp_path / f"c.{fmt}", pts, binary=binary, viewpoint_m=(0.1, 0.2, 0.3))
    back = read_cloud(path)
    # PCD/PLY store float32 (7 significant digits): 2 m → ≤ 0.25 µm; XYZ/NPY are exact-ish.
    atol = 3e-7 if fmt in ("pcd", "ply") else 1e-8
    assert back.points.shape == (257, 3) and np.allclose(back.points, pts, atol=atol)
    if fmt == "pcd":
        assert np.allclose(back.viewpoint_m, [0.1, 0.2, 0.3])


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
         "h.pcd:5: DATA 'binary_compressed' is not supported"),
        ("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n", "no DATA line"),
    ],
)  # fmt: skip
def test_malformed_pcd_names_the_line(tmp_path, text: str, message: str) -> None:
    (tmp_path / "h.pcd").write_bytes(text.encode("latin-1"))
    with pytest.raises(CloudFileError, match=message):
        read_cloud(tmp_path / "h.pcd")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("plx\n", "h.ply:1: a PLY file must start with 'ply'"),
        ("ply\nformat binary_big_endian 1.0\nend_header\n", "h.ply:2: format"),
        ("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
         "property float z\nend_header\n1 2 3\n", "header says 2 vertices"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
         "end_header\n1 2\n", "have no 'z'"),
    ],
)  # fmt: skip
def test_malformed_ply_names_the_line(tmp_path, text: str, message: str) -> None:
    (tmp_path / "h.ply").write_text(text)
    with pytest.raises(CloudFileError, match=message):
        read_cloud(tmp_path / "h.ply")


def test_xyz_errors_and_unknown_formats(tmp_path) -> None:
    (tmp_path / "a.xyz").write_text("# comment\n1 2 3\n1 2\n")
    with pytest.raises(CloudFileError, match=r"a\.xyz:3: need at least 3 numbers"):
        read_cloud(tmp_path / "a.xyz")
    with pytest.raises(CloudFileError, match=r"unknown cloud format '\.las'"):
        read_cloud(tmp_path / "a.las")
    with pytest.raises(CloudFileError, match="cannot read"):
        read_cloud(tmp_path / "missing.pcd")
