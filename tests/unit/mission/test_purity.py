"""mission/ is pure (STYLE.md rule 1): no MAVLink, no asyncio, no sockets, no file I/O."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

MISSION = Path(__file__).resolve().parents[3] / "mission"
BANNED_MODULES = ("pymavlink", "mavsdk", "asyncio", "socket", "serial")
BANNED_CALLS = ("open",)


def violations(source: str, name: str = "<source>") -> list[str]:
    """Every banned import and call in a module's source, as 'name:line: what'."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source, filename=name)):
        modules: list[str] = []
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            modules = [node.module]
        for module in modules:
            if module.split(".")[0] in BANNED_MODULES:
                found.append(f"{name}:{node.lineno}: imports {module}")
        if isinstance(node, ast.Call):
            func = node.func
            called = func.id if isinstance(func, ast.Name) else (
                func.attr if isinstance(func, ast.Attribute) else None)
            if called in BANNED_CALLS:
                found.append(f"{name}:{node.lineno}: calls {called}()")
    return found


def _mission_files() -> list[Path]:
    return sorted(MISSION.rglob("*.py"))


def test_there_are_mission_modules_to_check() -> None:
    names = {p.name for p in _mission_files()}
    assert {"area.py", "decomposition.py", "zigzag.py", "plan.py", "takeover.py"} <= names


@pytest.mark.parametrize("path", _mission_files(), ids=lambda p: str(p.relative_to(MISSION)))
def test_mission_module_is_pure(path: Path) -> None:
    assert violations(path.read_text(encoding="utf-8"), path.name) == []


@pytest.mark.parametrize("source", [
    "import socket",
    "import asyncio.events",
    "from pymavlink import mavutil",
    "from mavsdk.asyncio import System",
    "import serial as s",
    "with open('x') as f: pass",
    "import io\nio.open('x')",
])
def test_the_checker_catches_impurity(source: str) -> None:
    assert violations(source)


def test_the_checker_allows_pure_code() -> None:
    assert violations("import math\nfrom shapely.geometry import Polygon\nopened = 1\n") == []
