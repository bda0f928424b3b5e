"""The `shapo` command line: each subcommand runs on tiny data; bad input gives one line and exit code 1."""

from __future__ import annotations

import sys

import pytest
from typer.testing import CliRunner

from shapo_cli.cli import app, main
from shapo_cli.io.nocs import list_frames


def run_main(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["shapo", *args])
    with pytest.raises(SystemExit) as exc:
        main()
    out, err = capsys.readouterr()
    return int(exc.value.code or 0), out, err


def test_synth_command_writes_a_dataset(tmp_path):
    intr = tmp_path / "k.yaml"
    intr.write_text("fx: 200.0\nfy: 200.0\ncx: 79.5\ncy: 59.5\nwidth: 160\nheight: 120\n")
    out = tmp_path / "ds"
    result = CliRunner().invoke(
        app,
        [
            "synth",
            "--out",
            str(out),
            "--frames",
            "3",
            "--objects",
            "1-2",
            "--intrinsics",
            str(intr),
            "--seed",
            "4",
        ],
    )
    assert result.exit_code == 0, result.output
    assert len(list_frames(out)) == 3
    assert (out / "manifest.yaml").exists() and (out / "contact_sheet.png").exists()


def test_bad_input_is_one_line_and_exit_1(tmp_path, monkeypatch, capsys):
    code, _, err = run_main(
        monkeypatch, capsys, "synth", "--out", str(tmp_path / "x"), "--categories", "spoon"
    )
    assert code == 1
    assert err.strip().count("\n") == 0 and "unknown categories" in err
    code, _, err = run_main(
        monkeypatch,
        capsys,
        "synth",
        "--out",
        str(tmp_path / "x"),
        "--intrinsics",
        str(tmp_path / "nope.yaml"),
    )
    assert code == 1 and "nope.yaml" in err
    assert not (tmp_path / "x").exists()


def test_version(monkeypatch, capsys):
    code, out, _ = run_main(monkeypatch, capsys, "--version")
    assert code == 0 and out.strip()
