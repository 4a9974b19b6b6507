"""The teletwin command: subcommands, errors as messages, --help everywhere."""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from teletwin.cli.main import COMMANDS, EXIT_BROKEN_PIPE, build_parser, main


def test_help_everywhere(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (
        ["--help"],
        ["scene", "--help"],
        ["scene", "check", "--help"],
        ["clicks", "--help"],
        ["calibrate", "--help"],
        ["demo", "--help"],
    ):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 0
    assert "calibrate" in capsys.readouterr().out
    assert build_parser().prog == "teletwin"


def test_scene_check_and_show(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scene", "check", "smoke-lever"]) == 0
    out = capsys.readouterr().out
    assert "is valid" in out and "lever.position.x" in out
    assert main(["scene", "show", "smoke-lever"]) == 0
    out = capsys.readouterr().out
    assert "lever.handle_tip" in out and "seen by left,right" in out


def test_clicks_then_calibrate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    corr = tmp_path / "corr.json"
    assert (
        main(["clicks", "smoke-lever", "--features", "lever.*", "--seed", "2", "-o", str(corr)])
        == 0
    )
    assert "simulated clicks" in capsys.readouterr().out
    est = "lever.position.x,lever.position.y,lever.position.z,lever.yaw"
    assert (
        main(
            [
                "calibrate",
                "smoke-lever",
                str(corr),
                "--estimate",
                est,
                "--json",
                "--out",
                str(tmp_path / "cal"),
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert set(report) >= {
        "parameters",
        "rms_px_before",
        "rms_px_after",
        "points",
        "outliers",
        "unobservable",
        "converged",
    }
    assert report["rms_px_after"] < report["rms_px_before"]
    assert (tmp_path / "cal" / "scene.yaml").is_file()
    # The updated scene is a valid scene with the lever moved by about 4.5 cm.
    assert main(["scene", "check", str(tmp_path / "cal" / "scene.yaml")]) == 0


def test_errors_are_messages_not_tracebacks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["scene", "check", "nowhere"]) == 2
    assert "neither a built-in scene" in capsys.readouterr().err
    corr = tmp_path / "corr.json"
    corr.write_text('{"points": []}')
    assert main(["calibrate", "smoke-lever", str(corr), "--estimate", "lever.yaw"]) == 2
    assert "click at least 1 more" in capsys.readouterr().err


def _options(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(command path, parser, action) for every action of every (sub)command."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, (*path, name))
        elif not isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            yield path, parser, action


def test_every_option_says_what_it_is_and_its_default() -> None:
    seen = 0
    for path, parser, action in _options(build_parser()):
        where = f"teletwin {' '.join(path)} {'/'.join(action.option_strings) or action.dest}"
        text = parser._get_formatter()._expand_help(action) if action.help else ""
        assert text.strip(), f"{where} has no help"
        flag = isinstance(action.default, bool)
        if action.option_strings and not action.required and not flag:
            assert "default" in text.lower(), f"{where}: help {text!r} does not name its default"
        seen += 1
    assert seen >= 50  # every command's options were walked, not an empty parser


def test_the_command_list_matches_what_each_module_registers() -> None:
    full = build_parser()
    sub = next(a for a in full._actions if isinstance(a, argparse._SubParsersAction))
    registered = {c.dest: c.help for c in sub._choices_actions}
    assert registered == {name: help_text for name, (_, help_text) in COMMANDS.items()}


_SEEDED = [
    ["clicks", "smoke-lever", "-o", "corr.json"],
    ["calibrate", "smoke-lever", "corr.json"],
    ["demo"],
    ["site", "render", "smoke-lever", "-o", "x.png"],
    ["site", "capture", "space-ball", "-o", "x.npz"],
    ["fit", "sphere", "x.pcd"],
    ["perceive", "x.npz"],
    ["console"],
]


@pytest.mark.parametrize("argv", _SEEDED, ids=lambda a: " ".join(a[:2]))
@pytest.mark.parametrize("value", ["-5", "2.5", "99999999999"])
def test_a_bad_seed_is_one_line_naming_the_option_and_the_range(
    argv: list[str], value: str, tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        main([*argv, "--seed", value])
    assert info.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.endswith(
        f"error: argument --seed: expected a whole number from 0 to 4294967295, got '{value}'"
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["clicks", "smoke-lever", "-o", "{dir}"], "argument -o/--output: '{dir}' is a folder"),
        (["clicks", "smoke-lever", "-o", "c.yaml"], "'c.yaml': expected a file ending .json"),
        (["calibrate", "smoke-lever", "c.json", "--out", "{file}"], "'{file}' is a file"),
        (["demo", "--out", "{file}"], "argument --out: '{file}' is a file; expected a folder"),
        (["demo", "--out", "{file}/run"], "'{file}' is a file, not a folder"),
        (["site", "render", "smoke-lever", "-o", "x.txt"], "ending .png, .jpg or .jpeg"),
        (["site", "capture", "space-ball", "-o", "f.png"], "'f.png': expected a file ending .npz"),
        (["site", "capture", "space-ball", "-o", "f.npz", "--cloud", "c.las"], "ending .pcd"),
    ],
)
def test_bad_output_paths_are_one_line_errors(
    argv: list[str], message: str, tmp_path: Path, capsys
) -> None:
    (tmp_path / "file").write_text("")
    fill = {"dir": str(tmp_path), "file": str(tmp_path / "file")}
    with pytest.raises(SystemExit) as info:
        main([a.format(**fill) for a in argv])
    assert info.value.code == 2
    assert message.format(**fill) in capsys.readouterr().err.strip().splitlines()[-1]


def test_output_into_a_missing_folder_creates_it(tmp_path: Path, capsys) -> None:
    corr = tmp_path / "new" / "deeper" / "corr.json"
    assert main(["clicks", "smoke-lever", "--features", "lever.*", "-o", str(corr)]) == 0
    assert json.loads(corr.read_text())["points"]
    capsys.readouterr()


_HEAVY = ("mujoco", "cv2", "matplotlib", "viser", "scipy")


def _imported_after(code: str) -> list[str]:
    probe = f"import sys\n{code}\nprint(' '.join(m for m in {_HEAVY!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    return out.stdout.split()


def test_help_and_the_parser_import_no_heavy_library() -> None:
    assert _imported_after("from teletwin.cli.main import build_parser; build_parser(())") == []
    help_run = (
        "import contextlib, io\nfrom teletwin.cli.main import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])"
    )
    assert _imported_after(help_run) == []
    # Registering every command's options (each command's --help) stays as light.
    assert _imported_after("from teletwin.cli.main import build_parser; build_parser()") == []


def _with_stdout_to_a_closed_pipe(argv: list[str]) -> subprocess.CompletedProcess[str]:
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before a byte is written: every write fails
    try:
        return subprocess.run(
            [sys.executable, "-c", "import sys; from teletwin.cli.main import main; "
             "sys.exit(main())", *argv],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )  # fmt: skip
    finally:
        os.close(write_end)


@pytest.mark.parametrize(
    "argv", [["scene", "check", "smoke-lever"], ["scene", "show", "smoke-lever"]]
)
def test_a_reader_that_goes_away_ends_the_command_quietly(argv: list[str]) -> None:
    proc = _with_stdout_to_a_closed_pipe(argv)
    assert (proc.returncode, proc.stderr) == (EXIT_BROKEN_PIPE, "")
    assert EXIT_BROKEN_PIPE == 128 + signal.SIGPIPE


ROOT = Path(__file__).resolve().parents[2]


def readme_examples(text: str) -> list[tuple[str, int]]:
    """(command, expected exit code) of each line of the README's "Using it" block; a
    trailing comment ``# exits N: …`` gives the code, else 0."""
    block = text.split("## Using it", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    out = []
    for line in block.replace("\\\n", " ").splitlines():
        command, _, comment = line.partition("  #")
        if command.strip() and not command.startswith("source "):
            m = re.match(r"\s*exits (\d+)", comment)
            out.append((" ".join(command.split()), int(m[1]) if m else 0))
    return out


def test_readme_examples_are_found() -> None:
    examples = readme_examples((ROOT / "README.md").read_text())
    commands = [c for c, _ in examples]
    assert all(c.startswith("teletwin ") for c in commands) and len(commands) >= 10
    # what perceive and fit read is written by an example before them
    capture = next(i for i, c in enumerate(commands) if c.startswith("teletwin site capture"))
    assert "out/frame.npz" in commands[capture] and "out/ball.pcd" in commands[capture]
    assert capture < next(i for i, c in enumerate(commands) if "perceive out/frame.npz" in c)
    assert capture < next(i for i, c in enumerate(commands) if "fit sphere out/ball.pcd" in c)
    assert "out/" in (ROOT / ".gitignore").read_text().split()


@pytest.mark.slow
def test_readme_examples_run_as_written_in_order(tmp_path: Path) -> None:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env["MUJOCO_GL"] = "egl"
    for command, code in readme_examples((ROOT / "README.md").read_text()):
        proc = subprocess.run(
            ["bash", "-c", command], cwd=tmp_path, env=env, capture_output=True, text=True,
            timeout=300,
        )  # fmt: skip
        assert proc.returncode == code, f"{command}: exit {proc.returncode}\n{proc.stderr}"
        assert "Traceback" not in proc.stderr, command
    # everything the examples wrote is in the one ignored folder
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    for name in ("corr.json", "cal/scene.yaml", "run/report.html", "smoke.png", "ball.pcd"):
        assert (tmp_path / "out" / name).is_file(), name


def test_ctrl_c_is_one_line_and_exit_130(monkeypatch, capsys) -> None:
    from teletwin.cli import scene_cmd

    def interrupted(args: argparse.Namespace) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(scene_cmd, "_check", interrupted)
    assert main(["scene", "check", "smoke-lever"]) == 130
    assert capsys.readouterr().err == "teletwin: interrupted\n"
