"""All-or-nothing output folders.

Every output is written into a temporary sibling folder (``.DIR.partial-XXXX`` next to
``DIR``) and moved into place only when everything has been written, so a failure half-way
leaves no partial output. Files already in ``DIR`` are never deleted: a new file of the same
name replaces the old one, any other file stays.

    with staged_output(Path("out")) as tmp:
        (tmp / "plan.json").write_text(...)
"""

from __future__ import annotations

import logging
import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from mission.errors import InvalidInput

log = logging.getLogger(__name__)


def check_target(target: Path, field: str = "--out") -> Path:
    """``target`` made absolute; refused if it exists and is not a folder."""
    target = Path(target).expanduser().absolute()
    if target.exists() and not target.is_dir():
        raise InvalidInput(field, f"{target} exists and is not a folder",
                           "give a folder path (it is created if missing)")
    return target


def _move_into(staging: Path, target: Path) -> list[Path]:
    """Move every entry of ``staging`` into ``target`` (replacing same-named files)."""
    moved: list[Path] = []
    for entry in sorted(staging.iterdir()):
        dest = target / entry.name
        if entry.is_dir():
            dest.mkdir(exist_ok=True)
            moved.extend(_move_into(entry, dest))
            entry.rmdir()
        else:
            os.replace(entry, dest)
            moved.append(dest)
    return moved


@contextmanager
def staged_output(target: Path, field: str = "--out") -> Iterator[Path]:
    """Yield a temporary folder; on success its content lands in ``target``.

    If ``target`` does not exist the staging folder is renamed to it in one step. If it
    exists, each file is moved in with :func:`os.replace` (atomic per file). On any exception
    the staging folder is removed and ``target`` is left exactly as it was.
    """
    target = check_target(target, field)
    parent = target.parent
    created = [p for p in (parent, *parent.parents) if not p.exists()]
    try:
        parent.mkdir(parents=True, exist_ok=True)
        staging = parent / f".{target.name}.partial-{secrets.token_hex(4)}"
        staging.mkdir()  # not mkdtemp: the folder keeps the user's umask once renamed
    except OSError as exc:
        raise InvalidInput(field, f"cannot create a folder next to {target} ({exc})",
                           "give a folder you can write to") from exc
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        for folder in created:  # innermost first; only the empty ones this call made
            try:
                folder.rmdir()
            except OSError:
                break
        raise
    try:
        if not target.exists():
            try:
                staging.rename(target)
                log.debug("wrote %s", target)
                return
            except OSError:
                target.mkdir(parents=True, exist_ok=True)  # lost a race: merge below
        _move_into(staging, target)
        log.debug("merged outputs into %s", target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
