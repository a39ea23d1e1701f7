"""The README's examples run as written, so that they cannot rot.

What runs, and how:

- Every ```` ```python ```` block, in the order of the file. The blocks of one ``## `` section
  share one namespace (a later block of a section may use the names of an earlier one); each
  section starts afresh, so a section's examples never lean on another's.
- The ```` ```bash ```` blocks: of each ``&&``-joined command, those of this project (starting
  with ``segconsist``). ``pip install``, ``python -m pytest`` and ``cargo`` are not run here (this
  suite is what they run). The commands that go through the whole bundled sequence,
  ``segconsist demo`` and ``segconsist compare`` without ``--help`` (1,231 frames, the longest part
  of a README walk-through), run with ``--frames 470:560`` appended: the same command on its first
  90 frames. Every other ``segconsist`` command runs exactly as written.
- Blocks not meant to run (output listings, the Rust installer, the layout) are fenced with another
  language (``text``, or ``bash`` without a ``segconsist`` command); a fence without a language
  fails, so that nothing escapes by accident.

Everything runs as from the root of the clone, in a temporary folder holding a symlink to the
repository's ``data/`` (the files the examples write land there), with matplotlib's Agg backend.
A failing block names the README line that failed.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest

# The README runs as a newcomer would run it, commands and all: minutes, not seconds.
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
LANGUAGES = {"python", "bash", "text"}
SHORTEN = ["--frames", "470:560"]  # the demo's first 90 frames
LONG_COMMANDS = {"demo", "compare"}  # run over the whole bundled sequence unless shortened


@dataclass
class Block:
    language: str
    line: int  # the README line of the block's first code line
    code: str
    section: str


def readme_blocks(text: str) -> list[Block]:
    blocks: list[Block] = []
    section, fence, start, lines = "(top)", None, 0, []
    for number, line in enumerate(text.splitlines(), start=1):
        if fence is None:
            if line.startswith("```"):
                fence, start, lines = line[3:].strip(), number + 1, []
            elif line.startswith("## "):
                section = line[3:].strip()
        elif line.startswith("```"):
            blocks.append(Block(fence, start, "\n".join(lines) + "\n", section))
            fence = None
        else:
            lines.append(line)
    if fence is not None:
        raise AssertionError(f"README.md line {start - 1}: a code fence that is never closed")
    return blocks


BLOCKS = readme_blocks(README.read_text(encoding="utf-8"))
SECTIONS: dict[str, list[Block]] = {}
for _block in BLOCKS:
    if _block.language == "python":
        SECTIONS.setdefault(_block.section, []).append(_block)


def project_commands(block: Block) -> list[tuple[int, list[str]]]:
    """The ``segconsist`` commands of a bash block, each with its README line."""
    commands = []
    logical, first = "", None
    for offset, line in enumerate(block.code.splitlines()):
        first = block.line + offset if first is None else first
        line = line.split(" #", 1)[0].rstrip() if not line.lstrip().startswith("#") else ""
        if line.endswith("\\"):
            logical += line[:-1] + " "
            continue
        logical += line
        for part in logical.split("&&"):
            words = shlex.split(part)
            if words and words[0] == "segconsist":
                commands.append((first, words))
        logical, first = "", None
    return commands


COMMANDS: dict[str, tuple[int, list[str]]] = {}
for _block in BLOCKS:
    if _block.language == "bash":
        for _line, _words in project_commands(_block):
            COMMANDS.setdefault(shlex.join(_words), (_line, _words))


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    (tmp_path / "data").symlink_to(REPO / "data", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    return tmp_path


def test_every_fence_has_a_known_language():
    assert BLOCKS, "no code block found in README.md"
    unknown = [f"line {b.line - 1}: ```{b.language}" for b in BLOCKS if b.language not in LANGUAGES]
    assert not unknown, f"README.md fences need one of {sorted(LANGUAGES)}: {unknown}"
    # the parser sees the sections and commands a newcomer meets first
    assert "The kernel by example" in SECTIONS and "The consistency test" in SECTIONS
    assert "segconsist demo" in COMMANDS


def _readme_line(error: BaseException, block: Block) -> int:
    lines = [f.lineno for f in traceback.extract_tb(error.__traceback__) if f.filename == "README"]
    return lines[-1] if lines else block.line


@pytest.mark.parametrize("section", list(SECTIONS))
def test_python_blocks_run(section, workdir):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    readme_lines = README.read_text(encoding="utf-8").splitlines()
    # run as a script would be, so that a block guarded by `if __name__ == "__main__":` runs
    namespace: dict = {"__name__": "__main__"}
    for block in SECTIONS[section]:
        # padded so that line numbers in tracebacks are the README's
        code = compile("\n" * (block.line - 1) + block.code, "README", "exec")
        try:
            exec(code, namespace)
        except ModuleNotFoundError as error:
            if error.name and error.name.split(".")[0] != "segconsist":
                pytest.skip(f"README section {section!r} needs {error.name}: pip install '.[test]'")
            raise AssertionError(f"README.md line {_readme_line(error, block)}: {error}") from error
        except Exception as error:
            line = _readme_line(error, block)
            raise AssertionError(
                f"README.md line {line} (section {section!r}, block at line {block.line}) "
                f"failed: {type(error).__name__}: {error}\n    {readme_lines[line - 1].strip()}"
            ) from error


def _segconsist() -> list[str]:
    script = shutil.which("segconsist", path=str(Path(sys.executable).parent))
    return [script] if script else [sys.executable, "-m", "segconsist"]


@pytest.mark.parametrize(
    "command", [pytest.param(c, id=f"line{COMMANDS[c][0]}-{c}"[:60]) for c in COMMANDS]
)
def test_bash_commands_run(command, workdir):
    pytest.importorskip("pandas")
    pytest.importorskip("matplotlib")
    line, words = COMMANDS[command]
    arguments = words[1:]
    long = bool(arguments) and arguments[0] in LONG_COMMANDS and "--help" not in arguments
    if long:
        arguments = arguments + SHORTEN
    run = subprocess.run(
        _segconsist() + arguments,
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    shown = "segconsist " + shlex.join(arguments)
    assert run.returncode == 0, (
        f"README.md line {line}: `{shown}` exited with {run.returncode}\n"
        f"{run.stdout[-2000:]}\n{run.stderr[-2000:]}"
    )
    if long:
        out = arguments[arguments.index("--out") + 1] if "--out" in arguments else "segconsist-demo"
        assert (workdir / out / "report.html").is_file(), f"README.md line {line}: no report"
        assert re.search(r"\d", run.stdout), f"README.md line {line}: printed no summary"


def test_the_dask_block_runs_as_a_script_twice(workdir):
    # Saved as a file and run with python, twice in a row: the cluster's workers import the
    # script again (the __main__ guard), and the second run finds the first run's stores.
    pytest.importorskip("distributed")
    pytest.importorskip("zarr")
    (block,) = SECTIONS["Running on a cluster (`segconsist.dask`)"]
    script = workdir / "dask_example.py"
    script.write_text(block.code)
    for attempt in (1, 2):
        done = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, f"run {attempt}:\n{done.stderr[-3000:]}"
