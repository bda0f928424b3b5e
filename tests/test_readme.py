"""The README's commands work: every shell line in its code blocks is run (the expensive ones made cheap or
skipped, each by an explicit entry below) in README order, in a scratch folder beside the example captures."""

from __future__ import annotations

import os
import re
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from shapo_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: Commands not run, by prefix, with the reason. ``make demo``'s outputs are made by its stand-in instead.
SKIP = {
    "make demo": "sets up a virtual environment; its infer step runs below as STAND_INS['make demo']",
    "make test": "the test suite itself",
    "shapo train": "trains a detector for 85 minutes (tests/test_detect.py trains a tiny one)",
    "shapo fit-prior": "trains a prior for about 25 minutes (tests/test_prior_train.py trains a tiny one)",
}
#: What runs in place of a skipped command whose outputs later commands read (same outputs, no refinement).
_EX = "examples/captures/real275_640x480"
STAND_INS = {
    "make demo": f"shapo infer {_EX}/color.jpg --depth {_EX}/depth.png --intrinsics {_EX}/intrinsics.yaml "
    "--out out/demo --no-refine --format json",
}
#: Options appended to commands that would be slow as written (later options win): the same code paths on less.
CHEAPER = {
    "shapo infer": ["--no-refine", "--format", "json"],
    "shapo synth": ["--frames", "2"],
    "shapo export": ["--resolution", "24"],
    "shapo optimize": ["--iterations", "2", "--no-meshes"],
}


def readme_commands(text: str) -> list[str]:
    """Shell lines of the ```bash blocks: continuations joined, comments and blank lines dropped."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split(" #", 1)[0].strip() if not line.lstrip().startswith("#") else ""
            if line:
                out.append(" ".join(line.split()))
    return out


def _prefix(table: dict, command: str) -> str | None:
    return next((k for k in table if command == k or command.startswith(k + " ")), None)


def test_readme_commands_are_known():
    """Every README command either runs here or is skipped by name: a new one cannot slip through untested."""
    commands = readme_commands(README.read_text(encoding="utf-8"))
    assert "shapo --help" in commands and any(
        c.startswith("shapo evaluate out/demo") for c in (c.removeprefix(".venv/bin/") for c in commands)
    )
    for c in commands:
        c = c.removeprefix(".venv/bin/")
        assert c.startswith("shapo") or _prefix(SKIP, c), f"README command neither run nor skipped: {c}"


def test_readme_commands_run(tmp_path, monkeypatch):
    os.symlink(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    ran = []
    for command in readme_commands(README.read_text(encoding="utf-8")):
        command = command.removeprefix(".venv/bin/")
        skipped = _prefix(SKIP, command)
        if skipped:
            if skipped not in STAND_INS:
                continue
            command = STAND_INS[skipped]
        args = shlex.split(command)[1:]
        cheaper = _prefix(CHEAPER, command)
        if cheaper:
            args += CHEAPER[cheaper]
        res = runner.invoke(app, args, env={"COLUMNS": "120"})
        assert res.exit_code == 0, f"{command}\n{res.output}\n{res.exception!r}"
        ran.append(command)
    assert len(ran) >= 8, ran
    # the demo scores itself: a capture's ground truth pairs with the prediction infer wrote for it
    assert Path("out/demo/real275_640x480/poses.json").is_file()
    assert Path("out/refined/poses.json").is_file() and Path("mug.glb").is_file()


@pytest.mark.parametrize("name", ["cli.md", "formats.md", "benchmarks.md", "design.md", "experiments.md"])
def test_readme_links_resolve(name):
    assert f"](docs/{name})" in README.read_text(encoding="utf-8")
    assert (ROOT / "docs" / name).is_file()


def test_the_demo_stand_in_is_the_makefile_demo():
    """STAND_INS['make demo'] is `make demo`'s own infer command, only cheaper."""
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    ex = re.search(r"^EX\s*:?=\s*(\S+)", makefile, flags=re.M).group(1)
    line = next(x for x in makefile.splitlines() if "shapo infer" in x).replace("$(EX)", ex)
    assert STAND_INS["make demo"].startswith("shapo " + line.split("shapo ", 1)[1].strip() + " ")
