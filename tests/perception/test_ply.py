import pytest

from teletwin.errors import CloudFileError
from teletwin.perception.cloud_io import read_cloud


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("plx\n", "h.ply:1: a PLY file must start with 'ply'"),
        ("ply\nformat binary_big_endian 1.0\nend_header\n", "h.ply:2: format"),
        ("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
         "property float z\nend_header\n1 2 3\n", "header says 2 vertices"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
         "end_header\n1 2\n", "have no 'z'"),
        ("ply\nformat ascii 1.0\nelement vertex -1\nproperty float x\nproperty float y\n"
         "property float z\nend_header\n1 2 3\n",
         "h.ply:3: the vertex count must be a non-negative integer, got '-1'"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
         "property float z\nend_header\n1 2 zz\n", "h.ply:8: 'zz' is not a number"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float x\n"
         "property float z\nend_header\n1 2 3\n", "properties \\['x'\\] appear more than once"),
        ("ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\n"
         "property float y\nproperty float z\nend_header\n" + "\x00" * 12,
         "binary body has 12 bytes, 2 vertices of 12 bytes need 24"),
    ],
)  # fmt: skip
def test_malformed_ply_names_the_line(tmp_path, text: str, message: str) -> None:
    (tmp_path / "h.ply").write_bytes(text.encode("latin-1"))
    with pytest.raises(CloudFileError, match=message):
        read_cloud(tmp_path / "h.ply")
