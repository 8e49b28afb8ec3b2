"""One campaign per output folder: an advisory lock on `<out>/.campaign.lock`."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from clutch_ilc.errors import OutputError

LOCK = ".campaign.lock"


@contextmanager
def exclusive(out: Path) -> Iterator[None]:
    """Hold `out`/.campaign.lock: two campaigns must not write one folder
    (the second is refused at once, with OutputError)."""
    import fcntl

    with open(Path(out) / LOCK, "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise OutputError(f"{out}: another campaign is writing this folder (it holds "
                              f"{Path(out) / LOCK})") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
