"""`pkmlab identify` commands (see ``identify``)."""

from __future__ import annotations

from .identify import identify_app  # noqa: F401 - the group these commands join
