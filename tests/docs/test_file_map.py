"""The README's map of the files (its Layout section) names every module and Rust file of the
tree, and nothing that is not there."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / "python" / "segconsist"


def layout_block() -> str:
    readme = (REPO / "README.md").read_text()
    section = readme.split("## Layout\n", 1)[1].split("\n## ", 1)[0]
    return section.split("```text\n", 1)[1].split("```", 1)[0]


def room_lines() -> dict[str, str]:
    """The map's text per room of the package (a room's lines run until the next room)."""
    block = layout_block().split("python/segconsist/\n", 1)[1].split("\ntests/", 1)[0]
    rooms: dict[str, str] = {}
    room = ""
    for line in block.splitlines():
        named = re.match(r"^  (\w+)/\s", line)
        if named:
            room = named.group(1)
        elif re.match(r"^  \S", line):
            room = ""
        rooms[room] = rooms.get(room, "") + line + "\n"
    return rooms


def test_every_module_is_on_the_map():
    rooms = room_lines()
    missing = []
    for path in sorted(PACKAGE.rglob("*.py")):
        inner = path.relative_to(PACKAGE)
        room = inner.parts[0] if len(inner.parts) > 1 else ""
        text = rooms.get(room, "")
        named = (
            room and inner.name == "__init__.py" or re.search(rf"\b{re.escape(inner.name)}", text)
        )
        if not named:
            missing.append(str(inner))
    assert not missing, f"modules missing from the README's Layout: {missing}"


def test_every_rust_file_is_on_the_map():
    block = layout_block()
    missing = [
        str(path.relative_to(REPO))
        for path in sorted((REPO / "rust").rglob("*.rs"))
        if not re.search(rf"(?m)^{re.escape(str(path.relative_to(REPO)))}\s", block)
    ]
    assert not missing, f"Rust files missing from the README's Layout: {missing}"


def test_the_map_names_no_file_that_is_gone():
    rooms = room_lines()
    gone = []
    for room, text in rooms.items():
        folder = PACKAGE / room if room else PACKAGE
        for name in re.findall(r"\b(\w+\.py)\b", text):
            if not (folder / name).exists():
                gone.append(f"{room}/{name}" if room else name)
    block = layout_block()
    gone += [n for n in re.findall(r"(?m)^(rust/\S+\.rs)", block) if not (REPO / n).exists()]
    assert not gone, f"the README's Layout names files that are not in the tree: {gone}"
