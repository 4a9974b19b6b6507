"""Reading design-data YAML: hostile files get one short line naming the file and the line."""

from pathlib import Path

import pytest

from teletwin.errors import SceneError
from teletwin.scene import load_scene, load_world

CRATE = "objects:\n  crate: {kind: box, position: [1, 0, 0.5], size: [0.2, 0.3, 0.4]%s}\n"

# 9 levels of 9 aliases under a free-text field: 9⁹ ≈ 3.9e8 strings from ~700 bytes. The old
# loader built and printed them (8 levels: 21 s, 1 GB, a 300 MB error message).
LAUGHS = (
    'description:\n  - &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    + "".join(f"  - &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]\n" for i in range(1, 9))
)


def _write(tmp_path: Path, body: str | bytes, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    if isinstance(body, bytes):
        path.write_bytes(body)
    else:
        path.write_text(body)
    return path


def _refused(path: Path, match: str) -> str:
    with pytest.raises(SceneError, match=match) as info:
        load_scene(path)
    msg = str(info.value)
    assert str(path) in msg and "\n" not in msg
    assert len(msg) < 300, len(msg)  # a short line, whatever the file holds
    return msg


def test_non_utf8_bytes_name_the_offset(tmp_path: Path) -> None:
    path = _write(tmp_path, (CRATE % "").encode() + b"name: caf\xe9\n")
    _refused(path, r"not UTF-8 text \(byte 0xe9 at offset 85\)")


def test_a_5000_digit_integer_is_refused_with_its_line(tmp_path: Path) -> None:
    path = _write(tmp_path, CRATE % (", mass_kg: " + "9" * 5000))
    _refused(path, r"line 2 column \d+: an integer of 5000 digits \(at most 30\)")


def test_deep_nesting_is_refused_without_recursion_error(tmp_path: Path) -> None:
    path = _write(tmp_path, "[" * 100_000 + "]" * 100_000)
    _refused(path, r"line 1 column 33: nested deeper than 32 levels")


def test_billion_laughs_is_refused_before_expansion(tmp_path: Path) -> None:
    body = LAUGHS + "objects:\n  crate: {kind: box, size: *l8}\n"
    assert len(body.encode()) < 800
    _refused(_write(tmp_path, body), r"aliases expand to more than 100000 values")


def test_small_aliases_are_allowed(tmp_path: Path) -> None:
    # A modest alias still works: the same intrinsics for two cameras.
    intr = "{fx: 525, fy: 525, cx: 319.5, cy: 239.5, width: 640, height: 480}"
    body = (CRATE % "") + (
        f"cameras:\n  a: {{intrinsics: &k {intr}, position: [0, 0, 1], look_at: [1, 0, 0.5]}}\n"
        "  b: {intrinsics: *k, position: [0, 0.1, 1], look_at: [1, 0, 0.5]}\n"
    )
    scene = load_scene(_write(tmp_path, body))
    assert scene.camera("b").intrinsics.fx == 525.0


def test_six_levels_of_laughs_give_a_short_message(tmp_path: Path) -> None:
    # 9⁶ = 531,441 strings: cheap enough that the old loader got here and printed them all.
    body = LAUGHS.split("  - &l6")[0] + "objects:\n  crate: {kind: box, size: *l5}\n"
    _refused(_write(tmp_path, body), "aliases expand to more than 100000 values")


def test_a_cyclic_alias_is_refused(tmp_path: Path) -> None:
    _refused(_write(tmp_path, "a: &a [*a]\n"), r"line 1 column 8: an alias refers to the node")


def test_duplicate_keys_are_errors(tmp_path: Path) -> None:
    body = CRATE % "" + "  crate: {kind: sphere, radius: 0.1}\n"
    _refused(_write(tmp_path, body), r"line 3 column 3: key 'crate' appears twice")


def test_files_over_a_megabyte_are_refused(tmp_path: Path) -> None:
    path = _write(tmp_path, CRATE % "" + "#" * 1_000_001 + "\n")
    _refused(path, r"larger than 1000000 bytes")


def test_yaml_syntax_error_names_line_and_column(tmp_path: Path) -> None:
    _refused(_write(tmp_path, "objects: {crate: [1, 2\n"), r"not valid YAML: line 2 column 1")


def test_yaml_12_exponents_are_numbers_but_quoted_numbers_are_strings(tmp_path: Path) -> None:
    scene = load_scene(_write(tmp_path, CRATE % ", stiffness_n_per_m: 2e4, friction: 5e-1"))
    assert scene.objects["crate"].stiffness_n_per_m == 2.0e4
    assert scene.objects["crate"].friction == 0.5
    _refused(_write(tmp_path, CRATE % ", mass_kg: '2.5'"), r"mass_kg: expected a number, got '2.5'")


def test_world_files_are_read_the_same_way(tmp_path: Path) -> None:
    path = _write(tmp_path, b"scene: smoke-lever\nerrors: {lever.yaw: 0.1}\n# \xff\n", "w.yaml")
    with pytest.raises(SceneError, match=r"w.yaml: not UTF-8 text \(byte 0xff at offset 46\)"):
        load_world(path)
