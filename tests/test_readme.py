"""The README's Python example runs as written (with fewer grasps) and its CLI lines parse."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from equigrasp.cli import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"
pytestmark = pytest.mark.usefixtures("one_thread")


def section(title: str) -> str:
    text = README.read_text()
    return text[text.index(f"## {title}"):].split("\n## ", 1)[0]


def test_the_python_example_runs(tmp_path, monkeypatch):
    code = re.search(r"```python\n(.*?)```", section("In Python"), re.S).group(1)
    assert "n=64" in code
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code.replace("n=64", "n=4"), "README.md", "exec"), namespace)  # noqa: S102
    assert len(namespace["grasps"]) == 4 and 0.0 <= namespace["report"].summary["success_rate"] <= 1.0
    assert (tmp_path / "grasps.h5").is_file()


def test_every_command_at_a_glance_parses():
    block = re.search(r"```bash\n(.*?)```", section("The command line at a glance"), re.S).group(1)
    lines = block.replace("\\\n", " ").splitlines()
    parser = build_parser()
    for line in lines:
        command = line.split("#")[0].strip()
        for alternative in command.split(" | "):
            words = shlex.split(alternative)
            assert words[0] == "equigrasp", line
            # "[...]" marks an option (parsed like the rest), "a|b" either value (the first is taken)
            words = [w.strip("[]").split("|")[0] for w in words[1:]]
            parser.parse_args([w for w in words if w])
