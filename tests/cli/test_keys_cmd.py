"""``teletwin keys init DIR``: files written, clean one-line errors."""

from __future__ import annotations

import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography import x509

from teletwin.cli.main import main
from teletwin.link.keys import DEPLOYMENT_FILES


def test_init_writes_the_deployment_and_lists_it(tmp_path: Path, capsys) -> None:
    d = tmp_path / "deploy"
    assert (
        main(["keys", "init", str(d), "--valid-days", "10", "--user", "ann", "--user", "bo"]) == 0
    )
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"wrote 8 files to {d}:"
    assert [Path(line.strip()).name for line in out[1:9]] == list(DEPLOYMENT_FILES)
    assert out[9].startswith("masters allowed: ann, bo; certificates valid until ")
    assert sorted(p.name for p in d.iterdir()) == sorted(DEPLOYMENT_FILES)
    assert stat.S_IMODE((d / "ca.key").stat().st_mode) == 0o600
    assert [ln.split(":")[0] for ln in (d / "site.auth").read_text().splitlines()] == ["ann", "bo"]
    cert = x509.load_pem_x509_certificate((d / "site.pem").read_bytes())
    days = (cert.not_valid_after_utc - cert.not_valid_before_utc).total_seconds() / 86400
    assert days == pytest.approx(10.0, abs=2 / 1440)  # 10 days, plus the minute of slack


def _one_line_error(argv: list[str]) -> str:
    proc = subprocess.run(
        [sys.executable, "-m", "teletwin.cli.main", *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    return lines[-1]


def test_a_non_empty_folder_without_force_is_one_line_and_touches_nothing(tmp_path: Path) -> None:
    (tmp_path / "site.auth").write_text("keep:me\n")
    line = _one_line_error(["keys", "init", str(tmp_path)])
    assert line == (
        f"teletwin: error: {tmp_path}: is not empty; use --force to overwrite its deployment files"
    )
    assert (tmp_path / "site.auth").read_text() == "keep:me\n"
    assert main(["keys", "init", str(tmp_path), "--force"]) == 0
    assert (tmp_path / "site.auth").read_text() != "keep:me\n"


def test_a_folder_that_cannot_be_created_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("")
    line = _one_line_error(["keys", "init", str(tmp_path / "f" / "sub")])
    assert (
        line
        == f"teletwin: error: {tmp_path / 'f' / 'sub'}: cannot create the folder (Not a directory)"
    )
    line = _one_line_error(["keys", "init", str(tmp_path / "f")])
    assert line.endswith(f"{tmp_path / 'f'}: is a file; expected a folder for the deployment keys")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--valid-days", "0"], "argument --valid-days: --valid-days must be between 1 and 36500"),
        (["--valid-days", "x"], "argument --valid-days: expected a whole number of days"),
        (["--user", "a:b"], "users ['a:b'] must be distinct non-empty names"),
        (["--user", "a", "--user", "a"], "must be distinct"),
    ],
)
def test_bad_options_are_one_line_naming_the_option(
    argv: list[str], message: str, tmp_path: Path
) -> None:
    assert message in _one_line_error(["keys", "init", str(tmp_path / "k"), *argv])
