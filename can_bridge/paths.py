"""Where the DBC is: `dbc/clutch.dbc`, the single source of frame layout (SPEC §8).

In a source checkout or an editable install it is the repository's
`dbc/clutch.dbc`.  A wheel carries it as package data `can_bridge/clutch.dbc`
(a symbolic link to `../dbc/clutch.dbc` in git, copied by the build), so there
is one copy in git either way.
"""
from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent
_SOURCE = _HERE.parent / "dbc" / "clutch.dbc"
_PACKAGED = _HERE / "clutch.dbc"

#: Path of the DBC the codec, the nodes and the bus-load figure use.
DBC_PATH: Path = _SOURCE if _SOURCE.is_file() else _PACKAGED.resolve()
