import numpy as np
import pytest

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


def test_xyz_errors_and_unknown_formats(tmp_path) -> None:
    (tmp_path / "a.xyz").write_text("# comment\n1 2 3\n1 2\n")
    with pytest.raises(CloudFileError, match=r"a\.xyz:3: need at least 3 numbers"):
        read_cloud(tmp_path / "a.xyz")
    with pytest.raises(CloudFileError, match=r"unknown cloud format '\.las'"):
        read_cloud(tmp_path / "a.las")
    with pytest.raises(CloudFileError, match="cannot read") as info:
        read_cloud(tmp_path / "missing.pcd")
    # A missing file is named with its folder: the folder may be what is wrong.
    assert str(info.value).startswith(f"{tmp_path / 'missing.pcd'}: cannot read: ")
    with pytest.raises(CloudFileError) as info:
        read_cloud(tmp_path / "no" / "such.npy")
    assert str(info.value).startswith(f"{tmp_path / 'no' / 'such.npy'}: cannot read: ")


def test_empty_and_wrong_kind_files(tmp_path) -> None:
    for name in ("e.pcd", "e.ply", "e.xyz"):
        (tmp_path / name).write_bytes(b"")
        with pytest.raises(CloudFileError, match=rf"{name}: is empty \(0 bytes\)"):
            read_cloud(tmp_path / name)
    (tmp_path / "e.npy").write_bytes(b"")
    with pytest.raises(CloudFileError, match=r"e\.npy: not a \.npy array file"):
        read_cloud(tmp_path / "e.npy")
    np.savez(tmp_path / "z.npz", a=np.zeros((3, 3)))
    (tmp_path / "z.npz").rename(tmp_path / "z.npy")
    with pytest.raises(CloudFileError, match=r"z\.npy: is an \.npz archive, not a \.npy"):
        read_cloud(tmp_path / "z.npy")
    np.save(tmp_path / "c.npy", np.zeros((4, 3), complex))
    with pytest.raises(CloudFileError, match="must be real numbers"):
        read_cloud(tmp_path / "c.npy")


def test_pcd_and_ply_normals_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(3)
    pts, nrm = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    for name, binary in (("n.pcd", True), ("n.ply", True), ("a.pcd", False), ("a.ply", False)):
        back = read_cloud(write_cloud(tmp_path / name, pts, normals=nrm, binary=binary))
        assert back.normals is not None and np.allclose(back.normals, nrm, atol=1e-6)
    assert read_cloud(write_cloud(tmp_path / "p.pcd", pts)).normals is None
