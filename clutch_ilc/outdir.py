"""The output folder of a learning run or a campaign: the one check every
command that writes results into a folder goes through."""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

from clutch_ilc.errors import OutputError


class OutputExists(OutputError, FileExistsError):
    """The output folder already holds files, and the run would overwrite them."""


@contextmanager
def output_folder(out: Path, *, reuse: bool, subfolders: Sequence[str] = (),
                  exists_hint: str = "") -> Iterator[Path]:
    """Check and create the output folder `out` for the body of the `with`.

    `out` must be a folder or not exist; when it holds files it is refused
    (`OutputExists`, message + `exists_hint`) unless `reuse` (a resume, an
    overwrite the user asked for, a campaign folder that is its own resume
    point).  It is created with its parents and `subfolders`, and checked to
    be writable.  If the body raises while a folder this call created is
    still empty, that folder is removed again: a failed start leaves no
    empty folder behind (one holding files is kept)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} exists and is not a folder")
    if not reuse and out.is_dir() and any(out.iterdir()):
        raise OutputExists(f"{out} exists and is not empty" + (f": {exists_hint}" if exists_hint else ""))
    created = [p for p in (out / s for s in subfolders) if not p.exists()]
    created += [p for p in (out, *out.parents) if not p.exists()]
    try:
        for sub in ("", *subfolders):
            (out / sub).mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        _remove_empty(created)
        raise OutputError(f"cannot write to {out}: {exc.strerror}") from None
    try:
        yield out
    except BaseException:
        _remove_empty(created)
        raise


def _remove_empty(folders: Sequence[Path]) -> None:
    """rmdir each of `folders` (deepest first) that is empty; keep any other."""
    for p in sorted(folders, key=lambda p: len(p.parts), reverse=True):
        try:
            os.rmdir(p)
        except OSError:
            pass
